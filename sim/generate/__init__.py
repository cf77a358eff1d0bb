"""Dataset generation: random interaction episodes per hand and task, in parallel, resumable.

    from crosshand.sim.generate import GenerateConfig, run
    summary = run(load_config(GenerateConfig, "configs/data/tiny.yaml"))

`crosshand generate` is the CLI (crosshand/commands/generate.py). The measured-domain stand-in
(profile `real`: parameter prior, depth cameras, hidden labels) is sim/generate/measured.py.
Nothing heavy is imported here (envs, taichi and ray come with the run).
"""
from __future__ import annotations

from typing import Any

from crosshand.sim.generate.config import DomainConfig, EpisodeConfig, GenerateConfig, PriorSpec
from crosshand.sim.generate.seeds import episode_seed

__all__ = ["GenerateConfig", "EpisodeConfig", "DomainConfig", "PriorSpec", "episode_seed", "run", "plan"]


def __getattr__(name: str) -> Any:
    if name in ("run", "plan"):
        from crosshand.sim.generate import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'crosshand.sim.generate' has no attribute {name!r}")
