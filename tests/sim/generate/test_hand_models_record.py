"""A dataset root records the digest of each hand model it was written with; a resume after the
hand changed (rest pose, URDF, meshes) is refused before anything is written."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from crosshand.core.config import decode_config
from crosshand.core.errors import ConfigError
from crosshand.robots.fingerprint import hand_digest
from crosshand.sim.generate import GenerateConfig
from crosshand.sim.generate.run_folder import HAND_MODELS_FILE, refuse_changed_hands
from crosshand.sim.generate.runner import run
from support.folder_bytes import folder_bytes

STANDIN = f"{Path(__file__).resolve().parent / 'test_generate_standin.py'}:make_standin_env"


def _config(out: Path, episodes: int = 1):
    """The stand-in env of the generation tests (no taichi, no SAPIEN) with a registered hand."""
    return decode_config(GenerateConfig, {
        "out": str(out), "hands": ["ability"], "tasks": ["plasticine"], "episodes": episodes, "batch": 2, "seed": 5,
        "episode": {"n_primitives": 2, "steps_per_primitive": 3}, "env_factory": STANDIN, "backend": "local",
        "progress": False})


def test_resume_with_a_changed_hand_model_is_refused_and_changes_nothing(tmp_path):
    out = tmp_path / "d"
    run(_config(out))
    record = out / HAND_MODELS_FILE
    assert yaml.safe_load(record.read_text()) == {"ability": hand_digest("ability")}
    record.write_text(yaml.safe_dump({"ability": "0" * 64}))  # the folder was written by another ability model
    files = folder_bytes(out)
    with pytest.raises(ConfigError, match=r"other hand models of ability"):
        run(_config(out, episodes=2))
    assert folder_bytes(out) == files


def test_a_folder_without_the_record_resumes_and_gets_one(tmp_path):
    """Folders from before the record existed cannot be checked: they resume, and are recorded."""
    out = tmp_path / "d"
    run(_config(out))
    (out / HAND_MODELS_FILE).unlink()
    again = run(_config(out, episodes=2))
    assert again.written == 1 and again.already_complete == 1
    assert yaml.safe_load((out / HAND_MODELS_FILE).read_text()) == {"ability": hand_digest("ability")}


def test_the_record_check_itself(tmp_path):
    rec = tmp_path / HAND_MODELS_FILE
    refuse_changed_hands(rec, {"a": "x"}, tmp_path, "hint")  # no record: nothing to check
    rec.write_text(yaml.safe_dump({"a": "x", "b": "y"}))
    refuse_changed_hands(rec, {"a": "x", "c": "z"}, tmp_path, "hint")  # same a; c new, b not in this run
    with pytest.raises(ConfigError, match="other hand models of b"):
        refuse_changed_hands(rec, {"a": "x", "b": "w"}, tmp_path, "hint")
    rec.write_text("a: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        refuse_changed_hands(rec, {"a": "x"}, tmp_path, "hint")
    rec.write_text("- a list, not a mapping\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        refuse_changed_hands(rec, {"a": "x"}, tmp_path, "hint")
