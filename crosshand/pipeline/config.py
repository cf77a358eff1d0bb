"""The demo's scale knobs: one typed tree, decoded like every other config (YAML + dotted overrides).

    crosshand demo --out runs/demo                                  # configs/demo/default.yaml
    crosshand demo --config configs/demo/default.yaml sim.episodes=20 train.epochs=30 plan.samples=64

Each step's tool keeps its own preset (configs/data/tiny.yaml, configs/data/real_standin.yaml,
configs/learn/cotrain.yaml, configs/plan/tiny.yaml, a diagnosis model); the demo sets only what
changes the scale or the story, so a bigger run is a matter of these numbers.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Optional

from crosshand.core.errors import ConfigError
from crosshand.sim.generate.config import PriorSpec

# The key of the measured domain's hidden draws (sim/generate/sealed.py): the prior's values and the
# sensor noise of every episode come from it. Left to generate, a fresh one is drawn per labels
# folder, so two runs of the same demo on the same seeds measured different hidden frictions and
# noise (4.00 vs 3.87 mm) and the diagnosis answered differently. The demo fixes it: the same data on
# every machine and every run. It is public, so the labels are sealed from the diagnosis code (which
# never reads them before its answer), not from a person; `measured.secret=""` draws a fresh one.
DEMO_SECRET = hashlib.sha256(b"crosshand demo: measured domain").hexdigest()


@dataclass
class SimDataConfig:
    """Simulated interaction data of robot hands (crosshand generate, profile sim)."""
    preset: str = "configs/data/tiny.yaml"      # the generate preset the knobs below override
    hands: list[str] = field(default_factory=lambda: ["ability", "leap"])
    tasks: list[str] = field(default_factory=lambda: ["plasticine", "push"])
    episodes: int = 4                           # per hand and task
    steps_per_primitive: int = 8


@dataclass
class MeasuredConfig:
    """The measured domain: the human hand seen by depth cameras, parameters drawn from `hidden`
    and sealed in label files (crosshand generate, profile real, on configs/data/real_standin.yaml)."""
    preset: str = "configs/data/real_standin.yaml"
    hand: str = "human"
    episodes: int = 8
    primitives: int = 1                         # random primitives per episode, one after the other
    steps_per_primitive: int = 8
    seed: int = 1000
    # the hidden effect(s), replacing the preset's prior: "<instance>.<param>" -> distribution
    hidden: dict[str, PriorSpec] = field(default_factory=lambda: {
        "floor.friction": PriorSpec(dist="uniform", low=0.8, high=1.2)})
    camera_pixels: list[int] = field(default_factory=lambda: [160, 120])  # per camera (the preset: 640 x 480)
    points: int = 200                           # measured points per frame
    surface_radius: float = 0.003               # m: particle ball radius the cameras see (half the 1 cm grid's spacing)
    secret: str = DEMO_SECRET                   # the hidden draws' key (above); "" = a fresh one per run


@dataclass
class TrainStepConfig:
    """Both world models (crosshand train on `preset`); the same budget for each."""
    preset: str = "configs/learn/cotrain.yaml"
    cotrain_ratio: float = 1.0                  # sim : measured
    epochs: int = 3
    steps_per_epoch: int = 6
    batch_size: int = 8
    hidden: int = 32
    n_clusters: int = 2
    max_neighbors: int = 8
    resample_points: int = 200
    val_fraction: float = 0.25
    split_seed: int = 3                         # the hash split (learn.data.mixture) of the episode names
    horizons: list[int] = field(default_factory=lambda: [2, 4])
    cpu_threads: int = 1                        # torch threads: 1 stays fast when the cores are shared
    overrides: list[str] = field(default_factory=list)  # any further dotted keys of the train config


@dataclass
class PlanStepConfig:
    """Closed-loop planning on an unseen robot hand (crosshand plan on `preset`)."""
    preset: str = "configs/plan/tiny.yaml"
    hand: str = "xhand"
    letter: str = "X"
    samples: int = 16
    iterations: int = 2
    replans: int = 2
    oracle: bool = False                        # also plan with the simulator itself as dynamics
    # execute the best plan even when the model predicts no gain (the preset holds instead): on the
    # 1 cm demo grid a press rarely lowers the Chamfer to a letter, and a run that holds shows nothing
    hold_if_worse: bool = False
    # Coulomb coefficient of the table the robot presses on (None: the env's own). The robot acts in
    # the world the measured data comes from, whose table grips (the measured domain's hidden effect),
    # not in the frictionless one its simulated data was made in: on that one a press sets the dough
    # gliding for good, and the final Chamfer measures when the dough was looked at
    table_friction: Optional[float] = None
    overrides: list[str] = field(default_factory=list)


@dataclass
class DiagnoseStepConfig:
    """The simulator model the robot data came from, against the measured data."""
    model: str = "configs/demo/diagnose_model.yaml"
    window: int = 4                             # frames per re-initialised window
    fitter: str = "gauss_newton"                # gauss_newton | cma
    shortlist: int = 3
    max_rounds: int = 2
    numerical: bool = False                     # the substep pseudo-effect check (one more model per round)
    bootstrap_refits: int = 4                   # parametric-bootstrap refits correcting the reported parameters'
                                                # bias under the sensor noise (diagnose.bootstrap; 0: off)


@dataclass
class DemoConfig:
    out: str = "runs/demo"
    # the plasticine scene of the whole story: the robots' simulator, the measured domain (which adds
    # only its hidden effect) and the planner's simulator (with plan.table_friction's table); the diagnosis
    # model is this scene
    env: str = "configs/demo/plasticine.yaml"
    sim: SimDataConfig = field(default_factory=SimDataConfig)
    measured: MeasuredConfig = field(default_factory=MeasuredConfig)
    train: TrainStepConfig = field(default_factory=TrainStepConfig)
    plan: PlanStepConfig = field(default_factory=PlanStepConfig)
    diagnose: DiagnoseStepConfig = field(default_factory=DiagnoseStepConfig)
    min_free_disk_mb: float = 500.0             # refused before any work below this
    # steps whose Taichi kernels build without the advanced optimisation passes (sim.backend.kernel_build):
    # the compile-bound ones. On a cold cache (bench/compile.py --demo, 2-core CPU) step 1 spent 117 of
    # its 162 CPU s building kernels and step 3 45 of 54 s; a fast build takes ~0.3x the time and steps
    # ~1.45x slower, so the diagnosis (50 of 415 s were builds: it steps one model for minutes) keeps
    # the optimised build. Taichi's offline cache keys include the flag.
    fast_compile: list[str] = field(default_factory=lambda: ["1_data", "3_plan"])
    progress: bool = True

    def validate(self) -> None:
        if not self.out:
            raise ConfigError("out: the demo's output folder must be set")
        if self.measured.hand in self.sim.hands or self.plan.hand in self.sim.hands:
            raise ConfigError(f"sim.hands {self.sim.hands} must not contain the measured hand "
                              f"({self.measured.hand}) or the planning hand ({self.plan.hand}): the plan "
                              f"step shows a hand neither model saw")
        if "plasticine" not in self.sim.tasks:
            raise ConfigError(f"sim.tasks {self.sim.tasks} must include plasticine (the models are trained on it)")
        for name, n in (("sim.episodes", self.sim.episodes), ("measured.episodes", self.measured.episodes),
                        ("measured.primitives", self.measured.primitives),
                        ("train.epochs", self.train.epochs), ("train.steps_per_epoch", self.train.steps_per_epoch),
                        ("plan.samples", self.plan.samples), ("plan.replans", self.plan.replans)):
            if n < 1:
                raise ConfigError(f"{name} must be >= 1, got {n}")
        if self.plan.table_friction is not None and not self.plan.table_friction >= 0:
            raise ConfigError(f"plan.table_friction must be >= 0 (a Coulomb coefficient) or null, got "
                              f"{self.plan.table_friction}")
        if self.measured.episodes < 4:
            raise ConfigError(f"measured.episodes must be >= 4 (calibration and held-out episodes for the "
                              f"diagnosis, validation episodes for training), got {self.measured.episodes}")
        if len(self.measured.camera_pixels) != 2 or min(self.measured.camera_pixels) < 8:
            raise ConfigError(f"measured.camera_pixels must be [width, height] >= 8, got {self.measured.camera_pixels}")
        if self.measured.secret:
            try:
                ok = len(bytes.fromhex(self.measured.secret)) >= 16
            except ValueError:
                ok = False
            if not ok:
                raise ConfigError("measured.secret must be at least 32 hex digits, or \"\" for a fresh one per run")
        for k, spec in self.measured.hidden.items():
            spec.validate(f"measured.hidden.{k}")
        if not self.train.cotrain_ratio > 0:
            raise ConfigError(f"train.cotrain_ratio must be > 0 (the co-trained model sees sim data), got "
                              f"{self.train.cotrain_ratio}")
        taichi_steps = ("1_data", "3_plan", "4_diagnose")
        unknown = [k for k in self.fast_compile if k not in taichi_steps]
        if unknown:
            raise ConfigError(f"fast_compile: {unknown} are not steps that build Taichi kernels; choose from "
                              f"{', '.join(taichi_steps)}")
        from crosshand.diagnose.bootstrap import BootstrapConfig

        try:  # the correction's own rule, refused here before any step runs
            BootstrapConfig(refits=self.diagnose.bootstrap_refits).validate()
        except ConfigError as e:
            raise ConfigError(f"diagnose.bootstrap_refits: {e}") from None
        if self.min_free_disk_mb < 0:
            raise ConfigError(f"min_free_disk_mb must be >= 0, got {self.min_free_disk_mb}")


def load_demo_config(path: str | None, overrides: list[str]) -> DemoConfig:
    from crosshand.core.config import load_config

    return load_config(DemoConfig, path, overrides)
