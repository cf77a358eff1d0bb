"""The simulator as a model to diagnose: a solver config plus how measured episodes drive it.

    model:                        # configs/diagnose/*.yaml
      solver: {grid: ..., dt: ..., materials: {plasticine: ...}, effects: {gravity: ..., floor: ...}}
      particle_spacing: 0.005     # lattice spacing of the particles filled into the measured shape [m]
      surface_offset: null        # the surface beyond the outermost particles [m] (null: half a spacing)
      hand_friction: 0.5          # Coulomb mu of the hand proxies
      capacity: 400               # particles per scene (padding included): one compiled engine
      scenes: 48                  # scenes per batched solve: one compiled engine for every run
      settle_time: 0.0            # [s] the filled first frame settles this long before the replay

The material being measured is the first material of `solver.materials`; the floor is the
`floor` effect (a boundary); the hand is added as a `hand` colliders effect whose shapes are
fitted to the measured hand particles (hand_proxy.py).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from crosshand.core.config import config_to_yaml, decode_config, read_yaml
from crosshand.core.errors import ConfigError
from crosshand.sim.mpm.config import SolverConfig


@dataclass
class DiagnosisModel:
    solver: SolverConfig = field(default_factory=SolverConfig)
    particle_spacing: float = 0.005      # [m]
    surface_offset: Optional[float] = None  # how far the surface lies beyond the outermost particles
                                            # [m]; None: half a spacing
    hand_friction: float = 0.5           # [-]
    capacity: int = 400                  # particles per scene
    scenes: int = 48                     # scenes per batched solve
    material: Optional[str] = None       # the measured material (None: the first)
    settle_time: float = 0.0             # [s] an episode's first frame (the object at rest) is
                                         # simulated this long under the model's nominal parameters,
                                         # the hand's colliders off, before the replay starts from
                                         # the settled positions (at rest, unstressed): the filled
                                         # lattice is cut half a spacing above the table, where the
                                         # floor condition does not hold it, and would otherwise
                                         # drop in the first frames of every replay

    def validate(self) -> None:
        self.solver.validate()
        if not self.particle_spacing > 0:
            raise ConfigError(f"model.particle_spacing must be > 0 m, got {self.particle_spacing}")
        if not (self.settle_time >= 0.0 and self.settle_time < float("inf")):
            raise ConfigError(f"model.settle_time must be >= 0 s, got {self.settle_time}")
        if self.capacity < 1 or self.scenes < 1:
            raise ConfigError(f"model.capacity and model.scenes must be >= 1, got {self.capacity}, {self.scenes}")
        if "floor" not in self.solver.effects:
            raise ConfigError("model.solver.effects needs a `floor` (type: boundary): the table the object rests on")
        if "hand" in self.solver.effects:
            raise ConfigError("model.solver.effects: `hand` is reserved for the measured hand's proxies")
        name = self.material_name
        if name not in self.solver.materials:
            raise ConfigError(f"model.material {name!r} is not among the materials {list(self.solver.materials)}")

    @property
    def surface(self) -> float:
        return 0.5 * self.particle_spacing if self.surface_offset is None else float(self.surface_offset)

    @property
    def material_name(self) -> str:
        return self.material or next(iter(self.solver.materials))

    def copy(self) -> "DiagnosisModel":
        return copy.deepcopy(self)


def load_model(path: str | Path) -> DiagnosisModel:
    """A model YAML (a DiagnosisModel, or a bare solver config with materials/effects/grid)."""
    data = read_yaml(path)
    if "solver" not in data and ("materials" in data or "effects" in data or "grid" in data):
        data = {"solver": data}
    return decode_config(DiagnosisModel, data, str(path))


def model_to_yaml(model: DiagnosisModel) -> str:
    return config_to_yaml(model)


def model_values(model: DiagnosisModel) -> dict[str, Any]:
    """Every run-time parameter of the configured model: '<instance>.<param>' -> value."""
    out = {}
    for name, h in list(model.solver.materials.items()) + list(model.solver.effects.items()):
        for p in h.PARAMS:
            v = getattr(h, p)
            if v is not None:
                out[f"{name}.{p}"] = v
    return out
