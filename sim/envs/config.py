"""Env configs: dataclasses decoded by crosshand.core.config (YAML `type: plasticine | push`; unknown keys
are errors). Presets live in configs/envs/.

Time: a control step `dt` (one action, one observed frame) is `dt / physics_dt` SAPIEN steps; in the
plasticine task each SAPIEN step is also one coupling interval of `physics_dt / mpm.dt` MPM substeps.
Both ratios must be integers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence


from draccus.choice_types import ChoiceType

from crosshand.core.errors import ConfigError
from crosshand.core.registry import Registry, RegistryChoice
from crosshand.robots.sapien_hand import SapienHandConfig
from crosshand.sim.coupling.config import CouplingConfig
from crosshand.sim.effects import Effect
from crosshand.sim.materials import Material, VonMises

SHAPES = ("cube", "cylinder", "blob", "random")
UNSETTLED = ("error", "warn")  # what a dough that has not settled by dough.settle_max_time raises


def _ratio(a: float, b: float, what: str) -> int:
    n = a / b
    if not (b > 0 and a > 0) or abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ConfigError(f"{what}: {a:g} s / {b:g} s = {n:g} must be a positive integer")
    return int(round(n))


def _articulation_default() -> SapienHandConfig:
    return SapienHandConfig()


ENVS: Registry[type] = Registry("env", entry_point_group="crosshand.envs")


@dataclass
class EnvConfig(RegistryChoice, ChoiceType, registry=ENVS):
    """What both tasks share: the hand, batching, time steps, observation sizes, the table."""

    hand: str = "ability"                   # any robots registry uid (ability, allegro, ..., human, procedural/<seed>)
    batch: int = 1                          # B scenes advanced together
    dt: float = 0.05                        # control step = frame interval [s]
    physics_dt: float = 0.0025              # SAPIEN step (and coupling interval) [s]
    n_object_particles: int = 300           # No, observed object particles
    n_hand_particles: Optional[int] = None  # Ne; None: the hand description's particles.count
    interpolate_targets: bool = True        # ramp drive targets over a control step (else: step change)
    wrist_start: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.01, 1.0, 0.0, 0.0, 0.0])  # placement offset xyz (per task) + wrist wxyz
    wrist_start_jitter: float = 0.0         # uniform xy offset of the reset wrist [m], per scene seed
    table_friction: float = 0.8             # SAPIEN ground plane, static = dynamic [-]
    articulation: SapienHandConfig = field(default_factory=_articulation_default)

    def validate(self) -> None:
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ConfigError(f"batch must be an integer >= 1, got {self.batch}")
        self.physics_steps()
        if self.n_object_particles < 1:
            raise ConfigError(f"n_object_particles must be >= 1, got {self.n_object_particles}")
        if self.n_hand_particles is not None and self.n_hand_particles < 1:
            raise ConfigError(f"n_hand_particles must be >= 1 (or null), got {self.n_hand_particles}")
        if len(self.wrist_start) != 7 or math.sqrt(sum(x * x for x in self.wrist_start[3:])) < 1e-9:
            raise ConfigError(f"wrist_start must be xyz + a non-zero quaternion wxyz (7 numbers), got {self.wrist_start}")
        if self.wrist_start_jitter < 0 or self.table_friction < 0:
            raise ConfigError("wrist_start_jitter [m] and table_friction must be >= 0")
        if self.articulation.convex not in ("coacd", "hull"):
            raise ConfigError(f"articulation.convex must be coacd or hull, got {self.articulation.convex!r}")

    def physics_steps(self) -> int:
        """SAPIEN steps per control step."""
        return _ratio(self.dt, self.physics_dt, "dt / physics_dt (physics steps per control step)")

    @property
    def task(self) -> str:
        return EnvConfig.get_choice_name(type(self))


@dataclass
class DoughConfig:
    """The plasticine piece: a shape of a random size, resting on the table at `center`."""

    shape: str = "random"                   # cube | cylinder | blob (random rounded) | random (one of the three)
    size: list[float] = field(default_factory=lambda: [0.03, 0.06])  # [lo, hi] edge / diameter / blob diameter [m]
    height_ratio: list[float] = field(default_factory=lambda: [0.6, 1.0])  # [lo, hi] height / size (cube, cylinder)
    center: list[float] = field(default_factory=lambda: [0.0, 0.0])  # xy on the table [m]
    blob_roughness: float = 0.2             # relative radius variation of a blob [-]
    blob_flat: float = 0.2                  # a blob's bottom is cut flat at this fraction of its height [-] (raised
                                            # until its centre of mass lies over the cut face: sim/envs/dough.py)
    jitter: float = 0.5                     # lattice jitter, fraction of the particle spacing
    spacing: Optional[float] = None         # particle lattice spacing [m]; None: dx / 2 (8 per cell)
    # Settling before frame 0 (sim/envs/settle.py): the dough moves under gravity with the hand's colliders
    # off, its velocities zeroed at each peak of its kinetic energy, until from rest (v = C = 0) no particle
    # moves more than settle_drift in any of settle_check_frames frames (dt each); so no episode records
    # the dough's drop (unsettled: a 1.2 mm drop and a 0.5 mm bounce on the tiny preset)
    settle_drift: float = 1.0e-5            # [m] per frame: 1/20 of the depth sensor's 0.2 mm noise floor
    settle_max_time: float = 2.0            # [s] simulated at most (whole frames); 0: no settle (the dough as cut)
    settle_check_frames: int = 3            # frames from rest the criterion must hold in (> 1: a body that starts to
                                            # roll from rest moves 3x as far in its 2nd frame, 5x in its 3rd)
    settle_check_time: float = 0.0025       # [s] between the kinetic-energy readings (rounded to substeps)
    settle_unsettled: str = "error"         # at the cap: error (SimulationError naming the scenes) | warn

    def validate(self, dx: float) -> None:
        if self.shape not in SHAPES:
            raise ConfigError(f"dough.shape {self.shape!r}: choose one of {', '.join(SHAPES)}")
        for name in ("size", "height_ratio"):
            v = getattr(self, name)
            if len(v) != 2 or not 0 < v[0] <= v[1]:
                raise ConfigError(f"dough.{name} must be [lo, hi] with 0 < lo <= hi, got {v}")
        if len(self.center) != 2:
            raise ConfigError(f"dough.center must be xy (2 numbers) [m], got {self.center}")
        if not 0 <= self.blob_roughness < 0.5:
            raise ConfigError(f"dough.blob_roughness must lie in [0, 0.5), got {self.blob_roughness}")
        if not 0 <= self.blob_flat < 0.5:
            raise ConfigError(f"dough.blob_flat must lie in [0, 0.5), got {self.blob_flat}")
        if not 0 <= self.jitter <= 1:
            raise ConfigError(f"dough.jitter must lie in [0, 1], got {self.jitter}")
        for name in ("settle_max_time", "settle_drift", "settle_check_time"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"dough.{name} must be a finite number >= 0, got {v}")
        if self.settle_max_time > 0 and not (self.settle_drift > 0 and self.settle_check_time > 0):
            raise ConfigError(f"dough.settle_drift [m] and dough.settle_check_time [s] must be > 0 when the dough "
                              f"settles (settle_max_time {self.settle_max_time} s), got {self.settle_drift}, "
                              f"{self.settle_check_time}")
        if not isinstance(self.settle_check_frames, int) or self.settle_check_frames < 1:
            raise ConfigError(f"dough.settle_check_frames must be an integer >= 1, got {self.settle_check_frames}")
        if self.settle_unsettled not in UNSETTLED:
            raise ConfigError(f"dough.settle_unsettled {self.settle_unsettled!r}: choose one of {', '.join(UNSETTLED)}")
        if self.size[0] < 2 * self.particle_spacing(dx):
            raise ConfigError(f"dough.size {self.size[0]} m is less than two particle spacings "
                              f"({self.particle_spacing(dx)} m)")

    def particle_spacing(self, dx: float) -> float:
        return self.spacing if self.spacing is not None else 0.5 * dx


@dataclass
class MPMSetup:
    """The MPM domain over the table: a box of `workspace` extents [m] centred on the dough in x, y
    and from the table (z = 0) up, gridded at dx (plus the solver's wall padding)."""

    dx: float = 0.005                       # grid spacing [m]
    dt: float = 1e-4                        # substep [s]; physics_dt / dt substeps per coupling interval
    workspace: list[float] = field(default_factory=lambda: [0.16, 0.16, 0.10])  # x, y, z extents [m]
    padding: int = 3                        # wall cells at each grid border
    capacity: Optional[int] = None          # particles per scene (padding included); None: from dough.size
    check_every: int = 50                   # substeps between NaN / out-of-domain checks

    def validate(self) -> None:
        if not (self.dx > 0 and self.dt > 0):
            raise ConfigError(f"mpm.dx [m] and mpm.dt [s] must be > 0, got {self.dx}, {self.dt}")
        if len(self.workspace) != 3 or min(self.workspace) <= 0:
            raise ConfigError(f"mpm.workspace must be 3 positive extents [m], got {self.workspace}")


def _material_default() -> Material:
    return VonMises()


@EnvConfig.register_subclass("plasticine")
@dataclass
class PlasticineConfig(EnvConfig):
    """Plasticine reshaping: a hand over a piece of MPM plasticine on a table."""

    dough: DoughConfig = field(default_factory=DoughConfig)
    mpm: MPMSetup = field(default_factory=MPMSetup)
    material: Material = field(default_factory=_material_default)   # a crosshand.sim.materials Material (type: von_mises, ...)
    gravity: float = 9.81                   # [m/s^2] on the material (the hand: articulation.gravity)
    floor_friction: float = 0.5             # Coulomb coefficient of the MPM table [-]
    effects: dict[str, Effect] = field(default_factory=dict)  # extra crosshand.sim.effects (damping, adhesion, ...) by name
    coupling: CouplingConfig = field(default_factory=CouplingConfig)

    def validate(self) -> None:
        super().validate()
        self.mpm.validate()
        self.dough.validate(self.mpm.dx)
        self.coupling.validate()
        self.substeps()
        if self.floor_friction < 0 or self.gravity < 0:
            raise ConfigError("floor_friction and gravity must be >= 0")
        reserved = {"gravity", "floor", "hand"} & set(self.effects)
        if reserved:
            raise ConfigError(f"effects: names {sorted(reserved)} are reserved for the env's own effects")
        if min(self.dough.size[1] * (1 + self.dough.blob_roughness), 1e9) > min(self.mpm.workspace[:2]) - 4 * self.mpm.dx:
            raise ConfigError(f"dough.size up to {self.dough.size[1]} m does not fit mpm.workspace {self.mpm.workspace}")

    def substeps(self) -> int:
        """MPM substeps per physics (coupling) step."""
        return _ratio(self.physics_dt, self.mpm.dt, "physics_dt / mpm.dt (MPM substeps per coupling step)")


@dataclass
class BoxConfig:
    size: list[float] = field(default_factory=lambda: [0.06, 0.06, 0.06])  # full extents [m]
    mass: float = 0.1                       # [kg]
    friction: float = 0.5                   # box <-> table and box <-> hand (PhysX combines by average) [-]
    position: list[float] = field(default_factory=lambda: [0.0, 0.0])  # xy of the centre at reset [m]
    position_jitter: float = 0.0            # uniform xy offset at reset [m]
    yaw_range: list[float] = field(default_factory=lambda: [-0.5, 0.5])  # reset yaw uniform in [lo, hi] [rad]

    def validate(self) -> None:
        if len(self.size) != 3 or min(self.size) <= 0:
            raise ConfigError(f"box.size must be 3 positive extents [m], got {self.size}")
        if not self.mass > 0 or self.friction < 0 or self.position_jitter < 0:
            raise ConfigError("box.mass must be > 0 [kg], box.friction and box.position_jitter >= 0")
        if len(self.position) != 2 or len(self.yaw_range) != 2 or self.yaw_range[0] > self.yaw_range[1]:
            raise ConfigError("box.position is xy; box.yaw_range is [lo, hi] with lo <= hi")


@EnvConfig.register_subclass("push")
@dataclass
class PushConfig(EnvConfig):
    """Box pushing: a rigid box on the table in SAPIEN; object particles on its surface."""

    box: BoxConfig = field(default_factory=BoxConfig)
    box_particle_seed: int = 0              # seed of the surface sampling (fixed per config)

    def validate(self) -> None:
        super().validate()
        self.box.validate()


def load_env_config(path: Any = None, overrides: Sequence[str] = ()) -> EnvConfig:
    """A preset (`type: plasticine | push` at the top) + dotted overrides, validated."""
    from crosshand.core.config import decode_config, deep_merge, parse_overrides, read_yaml

    data = read_yaml(path) if path else {}
    data = deep_merge(data, parse_overrides(overrides))
    if "type" not in data:
        raise ConfigError(f"{path or 'env config'}: needs `type:` one of {', '.join(EnvConfig.get_known_choices())}")
    if isinstance(data.get("material"), dict) and "type" not in data["material"]:
        data["material"] = {"type": "von_mises", **data["material"]}  # overrides of the default material
    try:
        return decode_config(EnvConfig, data, source=str(path or "env config"))
    except ConfigError:
        raise
    except Exception as e:  # draccus ParsingError and friends: name the source
        raise ConfigError(f"{path or 'env config'}: {e}") from None
