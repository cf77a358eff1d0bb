"""Environments: plasticine reshaping (hand + MPM plasticine, two-way coupled) and box pushing
(hand + a rigid SAPIEN box). See base.py for the protocol and its typed data.

    from crosshand.sim.envs import make_env, load_env_config
    env = make_env(load_env_config("configs/envs/plasticine.yaml", ["hand=allegro", "batch=4"]))

Importing this package imports nothing heavy (sapien, taichi and torch come with the env modules).
"""
from __future__ import annotations

from typing import Any, Sequence

__all__ = ["make_env", "load_env_config", "Env", "EnvSpec", "EnvState", "Observation", "Action",
           "ActionSequence", "EnvConfig", "PlasticineConfig", "PushConfig", "TASKS"]

TASKS = ("plasticine", "push")


def make_env(config: Any) -> Any:
    """The env for a config (PlasticineConfig -> PlasticineEnv, PushConfig -> PushEnv)."""
    from crosshand.sim.envs.config import PlasticineConfig, PushConfig

    if isinstance(config, PlasticineConfig):
        from crosshand.sim.envs.plasticine import PlasticineEnv

        return PlasticineEnv(config)
    if isinstance(config, PushConfig):
        from crosshand.sim.envs.push import PushEnv

        return PushEnv(config)
    from crosshand.core.errors import ConfigError

    raise ConfigError(f"make_env: expected a PlasticineConfig or PushConfig, got {type(config).__name__}")


def load_env_config(path: Any = None, overrides: Sequence[str] = ()) -> Any:
    """YAML preset (with `type: plasticine | push`) + dotted overrides -> the env's config."""
    from crosshand.sim.envs.config import load_env_config as _load

    return _load(path, overrides)


def __getattr__(name: str) -> Any:
    if name in ("Env", "EnvSpec", "EnvState", "Observation", "Action", "ActionSequence"):
        from crosshand.sim.envs import base

        return getattr(base, name)
    if name in ("EnvConfig", "PlasticineConfig", "PushConfig"):
        from crosshand.sim.envs import config

        return getattr(config, name)
    raise AttributeError(f"module 'crosshand.sim.envs' has no attribute {name!r}")
