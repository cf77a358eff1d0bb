"""Batched 3D MLS-MPM (Taichi). See README.md for the substep recipe, layout and batching.

    from crosshand.sim.mpm import Solver, SolverConfig, MPMState
"""
from __future__ import annotations

from typing import Any

__all__ = ["Solver", "SolverConfig", "GridConfig", "StabilityConfig", "MPMState", "ModelInfo"]


def __getattr__(name: str) -> Any:  # lazy: the solver pulls in taichi
    if name == "Solver":
        from crosshand.sim.mpm.solver import Solver

        return Solver
    if name in ("SolverConfig", "GridConfig", "StabilityConfig"):
        from crosshand.sim.mpm import config

        return getattr(config, name)
    if name == "MPMState":
        from crosshand.sim.mpm.state import MPMState

        return MPMState
    if name == "ModelInfo":
        from crosshand.sim.params import ModelInfo

        return ModelInfo
    raise AttributeError(f"module 'crosshand.sim.mpm' has no attribute {name!r}")
