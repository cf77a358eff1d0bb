"""The deploy command's typed config (`configs/real/<preset>.yaml` + dotted overrides)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from crosshand.core.errors import ConfigError
from crosshand.plan.cem import CEMConfig
from crosshand.plan.motion import ActionSpaceConfig
from crosshand.real.drivers.ability_hand import AbilityHandConfig
from crosshand.real.drivers.sim_render import SimDepthConfig
from crosshand.real.drivers.xarm import XArmConfig
from crosshand.real.drivers.xhand import XHandConfig
from crosshand.real.perception.object import ObjectPerceptionConfig
from crosshand.real.safety import SafetyConfig

BACKENDS = ("sim", "hardware")
DYNAMICS = ("simulator", "checkpoint")
COSTS = ("chamfer", "emd")
TARGETS = ("flatten", "file")
HAND_DRIVERS = ("ability", "xhand")


@dataclass
class SimBackendConfig:
    env: str = "configs/envs/plasticine_tiny.yaml"   # the world: an env preset (its hand is `hand` below)
    overrides: list[str] = field(default_factory=list)  # dotted env overrides
    seed: int = 0
    render: SimDepthConfig = field(default_factory=SimDepthConfig)
    hand_occlusion: bool = True                       # the hand's meshes hide the object from the cameras


@dataclass
class HardwareConfig:
    hand_driver: str = "ability"                      # ability | xhand
    arm: XArmConfig = field(default_factory=XArmConfig)
    ability: AbilityHandConfig = field(default_factory=AbilityHandConfig)
    xhand: XHandConfig = field(default_factory=XHandConfig)
    control_dt: float = 0.05                          # s between commands of a primitive
    camera_fps: int = 30


@dataclass
class TargetConfig:
    kind: str = "flatten"       # flatten: the first perceived object pressed to height_ratio of its height
                                # file: a point cloud (.npy [N, 3] m, or any file trimesh reads; meshes sampled)
    height_ratio: float = 0.6
    path: str = ""
    count: int = 0              # file: points kept (FPS); 0: the perception's count

    def validate(self) -> None:
        if self.kind not in TARGETS:
            raise ConfigError(f"target.kind {self.kind!r}: choose one of {', '.join(TARGETS)}")
        if self.kind == "flatten" and not 0 < self.height_ratio <= 1:
            raise ConfigError(f"target.height_ratio must lie in (0, 1], got {self.height_ratio}")
        if self.kind == "file" and not self.path:
            raise ConfigError("target.kind = file needs target.path")


@dataclass
class PlannerConfig:
    dynamics: str = "simulator"   # simulator (sim backend: the env itself, the oracle) | checkpoint (world model)
    checkpoint: str = ""          # dynamics = checkpoint: a crosshand.learn checkpoint
    cost: str = "chamfer"         # chamfer | emd (Sinkhorn)
    table_penalty: float = 10.0   # cost per m of hand below the table (0: off)
    execute: int = 1              # primitives of each plan executed before replanning
    action_space: ActionSpaceConfig = field(default_factory=lambda: ActionSpaceConfig(horizon=1, steps=4))
    search: CEMConfig = field(default_factory=lambda: CEMConfig(samples=8, iterations=2))
    hold_if_worse: bool = True    # send nothing when the best plan is not predicted to beat the reference by
                                  # hold_margin: a robot that moves only to make things worse should stay
    hold_reference: str = "still"  # still: the dynamics' own prediction of holding the hand still for the
                                   # plan's length (a model's bias is on both sides); observed: the perceived object
    hold_margin: float = 0.0      # m of cost a plan must be predicted to gain

    def validate(self, backend: str) -> None:
        from crosshand.plan.closed_loop import check_hold_settings

        check_hold_settings(self.hold_reference, self.hold_margin, "planner.")
        if self.dynamics not in DYNAMICS:
            raise ConfigError(f"planner.dynamics {self.dynamics!r}: choose one of {', '.join(DYNAMICS)}")
        if self.dynamics == "simulator" and backend != "sim":
            raise ConfigError("planner.dynamics = simulator needs backend = sim (the simulator's state is the plan's "
                              "start); on hardware use planner.dynamics = checkpoint")
        if self.dynamics == "checkpoint" and not self.checkpoint:
            raise ConfigError("planner.dynamics = checkpoint needs planner.checkpoint (a world-model checkpoint)")
        if self.cost not in COSTS:
            raise ConfigError(f"planner.cost {self.cost!r}: choose one of {', '.join(COSTS)}")
        if not 1 <= self.execute <= self.action_space.horizon:
            raise ConfigError(f"planner.execute must lie in [1, horizon = {self.action_space.horizon}]")
        self.action_space.validate()
        self.search.validate()


@dataclass
class DeployConfig:
    backend: str = "sim"                              # sim | hardware
    rig: str = "configs/real/sim_ring4.yaml"          # camera calibration file
    hand: str = "ability"                             # robots registry uid
    task: str = "plasticine"
    steps: int = 2                                    # K: replans (each executes planner.execute primitives)
    goal_chamfer: float = 0.0                         # m: stop early when the perceived object is this close (0: off)
    perception: ObjectPerceptionConfig = field(default_factory=ObjectPerceptionConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    sim: SimBackendConfig = field(default_factory=SimBackendConfig)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    store_depth: bool = False                         # keep depth images in the episode (extra/depth)
    renders: bool = True                              # PNGs of perceived vs target per replan
    device: str = "cpu"                               # torch device of planning

    def validate(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend {self.backend!r}: choose one of {', '.join(BACKENDS)}")
        if self.steps < 1:
            raise ConfigError(f"steps must be >= 1, got {self.steps}")
        if self.hardware.hand_driver not in HAND_DRIVERS:
            raise ConfigError(f"hardware.hand_driver {self.hardware.hand_driver!r}: choose one of "
                              f"{', '.join(HAND_DRIVERS)}")
        if not self.hardware.control_dt > 0:
            raise ConfigError("hardware.control_dt must be > 0 s")
        self.perception.validate()
        self.planner.validate(self.backend)
        self.target.validate()
        self.safety.validate()


def load_deploy_config(path: str | Path | None, overrides: Sequence[str] = ()) -> DeployConfig:
    from crosshand.core.config import load_config

    return load_config(DeployConfig, path, overrides)
