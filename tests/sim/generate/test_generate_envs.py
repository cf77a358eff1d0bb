"""`crosshand generate` with the project's own envs (crosshand.sim.envs): the tiny preset end to end, and the
measured profile with the human hand. Slow on CPU (each env compiles its kernels once): `-m slow`."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crosshand.core.config import load_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate import GenerateConfig
from crosshand.sim.generate.runner import check_envs, run
from crosshand.core.io import list_episodes, read_episode, read_labels, validate_episode
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT
TINY = ROOT / "configs" / "data" / "tiny.yaml"


def test_env_section_typos_name_the_key(tmp_path):
    pytest.importorskip("sapien")
    cfg = load_config(GenerateConfig, TINY, [f"out={tmp_path}", "envs.plasticine.mpm.dxx=0.01"])
    with pytest.raises(ConfigError, match=r"envs.plasticine.*dxx"):
        check_envs(cfg)
    cfg = load_config(GenerateConfig, TINY, [f"out={tmp_path}", "envs.push.hand=allegro"])
    with pytest.raises(ConfigError, match=r"envs.push.hand: set by the generator"):
        check_envs(cfg)


def _fk_matches(ep) -> float:
    from crosshand.robots.registry import get_hand

    kin = get_hand(ep.embodiment).kinematics("cpu", "float64")
    import torch

    with torch.no_grad():
        X = kin.particles(torch.as_tensor(ep.hand_qpos, dtype=torch.float64),
                          torch.as_tensor(ep.wrist_pose, dtype=torch.float64)).numpy()
    return float(np.abs(X - ep.hand_particles).max())


@pytest.mark.slow
def test_tiny_preset_end_to_end_with_the_real_envs(tmp_path, ti_backend):
    cfg = load_config(GenerateConfig, TINY, [f"out={tmp_path / 'd'}", "backend=local", "progress=false"])
    summary = run(cfg)
    assert summary.written == 4 and not summary.failures, summary.failures
    for p in list_episodes(tmp_path / "d"):
        validate_episode(p)
        ep = read_episode(p)
        assert ep.n_frames == 5 and ep.domain == "sim" and ep.has_correspondence
        assert _fk_matches(ep) < 1e-5  # hand particles are FK of the recorded (measured) joints
        if ep.task == "plasticine":
            assert ep.meta.params["scene"]["plasticine.E"] == pytest.approx(2e5)
        assert np.abs(ep.hand_particles[-1] - ep.hand_particles[0]).max() > 1e-3  # the hand moved


@pytest.mark.slow
def test_measured_profile_with_the_human_hand(tmp_path, ti_backend):
    prior = ("{plasticine.yield_stress: {dist: loguniform, low: 6.0e3, high: 1.5e4}, "
             "floor.friction: {dist: uniform, low: 0.6, high: 1.2}, gravity.direction: {dist: tilt, max_deg: 2.0}}")
    cfg = load_config(GenerateConfig, TINY, [
        f"out={tmp_path / 'd'}", "backend=local", "progress=false", "hands=[human]", "tasks=[plasticine]",
        "episodes=1", "batch=1", "domain.profile=real", f"domain.labels={tmp_path / 'labels'}", f"domain.prior={prior}",
        "domain.observe.count=128", "domain.observe.surface_radius=0.003"])
    summary = run(cfg)
    assert summary.written == 1 and not summary.failures, summary.failures
    p = list_episodes(tmp_path / "d")[0]
    validate_episode(p)
    ep = read_episode(p)
    assert ep.embodiment == "human" and ep.domain == "real" and not ep.has_correspondence
    assert ep.object_particles.shape == (5, 128, 3) and ep.extra["object_visible"].any(axis=1).all()
    assert _fk_matches(ep) < 1e-5
    labels = read_labels(tmp_path / "labels", p)
    assert labels["scene_params"]["plasticine.yield_stress"] == pytest.approx(labels["prior_draws"]["plasticine.yield_stress"], rel=1e-6)
    assert "yield_stress" not in ep.meta.config and "scene" not in ep.meta.params
