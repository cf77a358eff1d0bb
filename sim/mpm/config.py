"""The static model of a solver: grid, time step, materials, effects, stability settings."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from crosshand.core.errors import ConfigError
from crosshand.sim.effects import Boundary, Effect, Gravity
from crosshand.sim.materials import Material, VonMises


@dataclass
class GridConfig:
    """A dense grid of res[0] x res[1] x res[2] nodes spaced dx, node (0,0,0) at `lo`.

    Particles must stay inside [lo + dx, lo + (res - 2) dx] (the quadratic B-spline stencil); the
    outer `padding` cells are where default walls sit."""

    res: tuple[int, int, int] = (32, 32, 32)   # nodes per axis
    dx: float = 0.01                           # node spacing [m]
    lo: tuple[float, float, float] = (0.0, 0.0, 0.0)  # position of node (0,0,0) [m]
    padding: int = 3                           # wall cells at each border

    def validate(self) -> None:
        if len(self.res) != 3 or any(int(r) != r or r < 2 * self.padding + 3 for r in self.res):
            raise ConfigError(f"grid.res must be 3 integers >= 2 padding + 3 = {2 * self.padding + 3}, got {list(self.res)}")
        if not self.dx > 0:
            raise ConfigError(f"grid.dx must be > 0 [m], got {self.dx}")
        if len(self.lo) != 3:
            raise ConfigError(f"grid.lo must be 3 numbers [m], got {list(self.lo)}")
        if self.padding < 1:
            raise ConfigError(f"grid.padding must be >= 1 cell, got {self.padding}")

    @property
    def hi(self) -> tuple[float, float, float]:
        return tuple(self.lo[d] + (self.res[d] - 1) * self.dx for d in range(3))  # type: ignore[return-value]


@dataclass
class StabilityConfig:
    elastic_cfl: float = 0.5     # C in dt < C dx / c_wave
    velocity_cfl: float = 0.5    # c in v_max dt < c dx (checked with the checks below)
    check_every: int = 50        # substeps between NaN/inf and out-of-domain checks; 0: never

    def validate(self) -> None:
        if not (0 < self.elastic_cfl <= 1.0 and 0 < self.velocity_cfl <= 1.0):
            raise ConfigError(f"stability: elastic_cfl and velocity_cfl must lie in (0, 1], got "
                              f"{self.elastic_cfl}, {self.velocity_cfl}")
        if self.check_every < 0:
            raise ConfigError(f"stability.check_every must be >= 0, got {self.check_every}")


def _default_materials() -> dict[str, Material]:
    return {"plasticine": VonMises()}


def _default_effects() -> dict[str, Effect]:
    return {"gravity": Gravity(), "walls": Boundary(mode="slip")}


@dataclass
class SolverConfig:
    grid: GridConfig = field(default_factory=GridConfig)
    dt: float = 1e-4                           # substep [s]
    materials: dict[str, Material] = field(default_factory=_default_materials)
    effects: dict[str, Effect] = field(default_factory=_default_effects)
    stability: StabilityConfig = field(default_factory=StabilityConfig)

    def validate(self) -> None:
        self.grid.validate()
        self.stability.validate()
        if not self.dt > 0:
            raise ConfigError(f"dt must be > 0 [s], got {self.dt}")
        if not self.materials:
            raise ConfigError("materials: a scene needs at least one material")
        both = set(self.materials) & set(self.effects)
        if both:
            raise ConfigError(f"names used for both a material and an effect: {sorted(both)}")
        for name in list(self.materials) + list(self.effects):
            if not name.isidentifier():
                raise ConfigError(f"material/effect name {name!r} must be an identifier (letters, digits, _)")
        for stage in ("grid", "particle"):
            stage_order(self.effects, stage)  # unknown `after` names and cycles are errors here


def stage_order(effects: Mapping[str, Effect], stage: str) -> list[str]:
    """Names of the effects of `stage` ("grid" or "particle"; STAGE "both" is in both) in the order
    the substep runs them: by `order` (None: the class's ORDER), ties in config order, then each
    effect moved after the effects its `after` names (names of the other stage, or of effects not
    in the config, are ConfigErrors; so is a cycle)."""
    index = {name: i for i, name in enumerate(effects)}
    names = [n for n, e in effects.items() if e.STAGE in (stage, "both")]
    names.sort(key=lambda n: (effects[n].stage_order, index[n]))
    for n in names:
        for a in effects[n].after:
            if a not in effects:
                raise ConfigError(f"effects.{n}.after: no effect {a!r}; effects: {', '.join(effects)}")
            if effects[a].STAGE not in (stage, "both") and effects[n].STAGE != "both":
                raise ConfigError(f"effects.{n}.after: {a!r} runs in the {effects[a].STAGE} stage, "
                                  f"{n!r} in the {effects[n].STAGE} stage")
    out: list[str] = []
    placing: set[str] = set()

    def place(n: str) -> None:  # depth-first: everything n must follow goes first
        if n in out:
            return
        if n in placing:
            raise ConfigError(f"effects: `after` makes a cycle through {n!r}")
        placing.add(n)
        for a in effects[n].after:
            if a in names:
                place(a)
        placing.discard(n)
        out.append(n)

    for n in names:
        place(n)
    return out
