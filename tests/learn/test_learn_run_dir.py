"""Run folders of the trainer: which config changes a resume accepts (crosshand.learn.train.run_dir)."""
from __future__ import annotations

from crosshand.learn.train.run_dir import differing_keys


def test_a_key_missing_from_an_older_config_counts_as_its_default():
    """A run folder written before model.prior_inputs existed resumes while it is left at its
    default, and is refused once it is set; without defaults the missing key is a difference."""
    old = {"model": {"hidden": 128}, "optim": {"lr": 1e-3}}
    defaults = {"model": {"hidden": 64, "prior_inputs": []}, "optim": {"lr": 1e-3}}
    same = {"model": {"hidden": 128, "prior_inputs": []}, "optim": {"lr": 1e-3}}
    assert differing_keys(old, same, defaults) == []
    assert differing_keys(old, same) == ["model.prior_inputs"]
    changed = {"model": {"hidden": 128, "prior_inputs": ["follows_hand"]}, "optim": {"lr": 1e-3}}
    assert differing_keys(old, changed, defaults) == ["model.prior_inputs"]
    # a key the old config has is compared as written, never replaced by the default
    assert differing_keys(old, {"model": {"hidden": 64, "prior_inputs": []}, "optim": {"lr": 1e-3}}, defaults) == ["model.hidden"]
