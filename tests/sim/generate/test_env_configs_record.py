"""A dataset root records the resolved env config of each task and hand (preset file, overrides and
the env's code defaults); a resume after any of them changed is refused before anything is
written, since the generate config names only the preset's path."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from crosshand.core.config import decode_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate import GenerateConfig
from crosshand.sim.generate.envs import load_factory
from crosshand.sim.generate.run_folder import ENV_CONFIGS_FILE, refuse_changed_envs
from crosshand.sim.generate.runner import run
from support.folder_bytes import folder_bytes

FACTORY = f"{Path(__file__).resolve()}:make_env"
STANDIN = f"{Path(__file__).resolve().parent / 'test_generate_standin.py'}:make_standin_env"  # no taichi, no SAPIEN


@dataclasses.dataclass
class _EnvConfig:
    """What a factory's check decodes a section into (the project's envs: EnvConfig)."""
    hand: str
    batch: int
    settle_drift: float
    sizes: tuple[float, float] = (0.03, 0.04)


SETTLE_DEFAULT = 1e-5   # stands for an env default in code; the tests change it as a code change would


def check_section(task: str, hand: str, batch: int, section: dict) -> _EnvConfig:
    return _EnvConfig(hand=hand, batch=batch, settle_drift=section.get("settle_drift", SETTLE_DEFAULT))


def make_env(task: str, hand: str, batch: int, section: dict, arch: str = "cpu"):
    standin, _ = load_factory(STANDIN)
    return standin(task, hand, batch, {}, arch)


def _config(out: Path, episodes: int = 1, **section):
    return decode_config(GenerateConfig, {
        "out": str(out), "hands": ["ability"], "tasks": ["plasticine"], "episodes": episodes, "batch": 2, "seed": 5,
        "episode": {"n_primitives": 2, "steps_per_primitive": 3}, "env_factory": FACTORY, "backend": "local",
        "progress": False, "envs": {"plasticine": section} if section else {}})


def _module_globals() -> dict:
    """The factory module as the generator loaded it (a file path is loaded once per process)."""
    _, check = load_factory(FACTORY)
    return check.__globals__


def test_the_record_holds_the_resolved_config_without_hand_and_batch(tmp_path):
    out = tmp_path / "d"
    run(_config(out))
    assert yaml.safe_load((out / ENV_CONFIGS_FILE).read_text()) == {
        "plasticine": {"ability": {"settle_drift": SETTLE_DEFAULT, "sizes": [0.03, 0.04]}}}


def test_a_changed_env_default_refuses_the_resume_and_changes_nothing(tmp_path, monkeypatch):
    out = tmp_path / "d"
    run(_config(out))
    again = run(_config(out, episodes=2))  # the same env: resumes (the tuple round trip is no difference)
    assert again.written == 1 and again.already_complete == 1
    monkeypatch.setitem(_module_globals(), "SETTLE_DEFAULT", 2e-5)
    files = folder_bytes(out)
    with pytest.raises(ConfigError, match=r"another plasticine env for ability: settle_drift differ"):
        run(_config(out, episodes=3))
    assert folder_bytes(out) == files


def test_a_folder_without_the_record_resumes_and_gets_one(tmp_path):
    out = tmp_path / "d"
    run(_config(out))
    (out / ENV_CONFIGS_FILE).unlink()
    again = run(_config(out, episodes=2))
    assert again.written == 1
    assert (out / ENV_CONFIGS_FILE).is_file()


def test_the_record_check_itself(tmp_path):
    rec = tmp_path / ENV_CONFIGS_FILE
    new = {"push": {"a": {"x": 1, "y": {"z": 2}}}}
    refuse_changed_envs(rec, new, tmp_path, "hint")   # no record: nothing to check
    rec.write_text(yaml.safe_dump({"push": {"a": {"x": 1, "y": {"z": 2}}, "b": {"x": 5}}}))
    refuse_changed_envs(rec, {**new, "plasticine": {"a": {"x": 0}}}, tmp_path, "hint")  # b not run; plasticine new
    with pytest.raises(ConfigError, match=r"y\.z differ \(y\.z: 2 -> 3"):
        refuse_changed_envs(rec, {"push": {"a": {"x": 1, "y": {"z": 3}}}}, tmp_path, "hint")
    with pytest.raises(ConfigError, match=r"w differ \(values not shown"):
        refuse_changed_envs(rec, {"push": {"a": {"x": 1, "y": {"z": 2}, "w": 0}}}, tmp_path, "hint",
                            show_values=False)
    rec.write_text("push: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        refuse_changed_envs(rec, new, tmp_path, "hint")
