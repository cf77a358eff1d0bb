"""The config of `crosshand generate` (one typed tree; presets in configs/data/).

    out: runs/data/tiny                # dataset root: <out>/<hand>/<task>/<hand>-<task>-<index>.h5
    hands: [ability, allegro]          # robots registry uids
    tasks: [plasticine, push]
    episodes: 100                      # per hand and task
    seed: 0                            # episode seeds derive from (seed, hand, task, index)
    batch: 4                           # scenes per env: episodes simulated side by side
    episode: {n_primitives: 1, steps_per_primitive: 20, primitives: []}
    envs: {plasticine: {preset: configs/envs/plasticine.yaml, mpm: {dx: 0.005}}}   # per task
    domain: {profile: sim}             # or real: prior, cameras, labels (sim/generate/measured.py)
    backend: ray                       # ray | local (in-process, serial: tests and debugging)

Unknown keys anywhere are errors naming the dotted key (the env sections are checked by the env's
own config class before any work starts).

`env_factory` names Python code that the generator imports and runs in every worker: a data
preset is a program, not only data. Read a preset from elsewhere before running it.

A dataset root belongs to one resolved config (`<out>/generate_config.yaml`): a re-run with
another one is refused naming the differing keys (sim/generate/run_folder.py); only the keys that
change how, not what, is generated may differ (EXECUTION_KEYS), and `episodes` (episode i is the
same whatever the count).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Optional

from crosshand.core.errors import ConfigError
from crosshand.sim.observe.observer import ObserverConfig

PROFILES = ("sim", "real")
BACKENDS = ("ray", "local")
DISTRIBUTIONS = ("fixed", "uniform", "loguniform", "normal", "tilt")
COMPRESSIONS = (None, "gzip", "lzf")
_NAME = re.compile(r"^[A-Za-z0-9_]+$")


@dataclass
class EpisodeConfig:
    """One episode = reset + n_primitives primitives, each sampled uniformly from the hand's
    primitive space (name uniform among `primitives`, parameters uniform inside their bounds) and
    executed over steps_per_primitive control steps. T = 1 + n_primitives * steps_per_primitive."""
    n_primitives: int = 1
    steps_per_primitive: int = 20
    primitives: list[str] = field(default_factory=list)  # subset of the env's primitive names; [] = all

    def validate(self) -> None:
        if self.n_primitives < 1 or self.steps_per_primitive < 2:
            raise ConfigError(f"episode: n_primitives must be >= 1 and steps_per_primitive >= 2, got "
                              f"{self.n_primitives}, {self.steps_per_primitive}")

    @property
    def n_frames(self) -> int:
        return 1 + self.n_primitives * self.steps_per_primitive


@dataclass
class PriorSpec:
    """A distribution of one parameter, drawn once per episode.

    fixed: value (a number) or vector (a list) | uniform: [low, high] | loguniform: [low, high]
    (both > 0) | normal: mean, std (clipped to [low, high] when given) | tilt: a unit direction
    within max_deg of `vector` (default straight down, for gravity.direction), uniform over the
    spherical cap."""
    dist: str = "uniform"
    low: Optional[float] = None
    high: Optional[float] = None
    mean: Optional[float] = None
    std: Optional[float] = None
    value: Optional[float] = None  # fixed: the value
    vector: Optional[list[float]] = None  # fixed: a vector value; tilt: the nominal direction
    max_deg: Optional[float] = None  # tilt: largest angle from `value` [deg]

    def validate(self, where: str) -> None:
        if self.dist not in DISTRIBUTIONS:
            raise ConfigError(f"{where}.dist {self.dist!r}: choose one of {', '.join(DISTRIBUTIONS)}")
        if self.dist == "fixed" and (self.value is None) == (self.vector is None):
            raise ConfigError(f"{where}: dist fixed needs exactly one of value (a number) or vector (a list)")
        need = {"fixed": (), "uniform": ("low", "high"), "loguniform": ("low", "high"),
                "normal": ("mean", "std"), "tilt": ("max_deg",)}[self.dist]
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ConfigError(f"{where}: dist {self.dist} needs {', '.join(missing)}")
        if self.dist in ("uniform", "loguniform") and not self.low <= self.high:
            raise ConfigError(f"{where}: low {self.low} must be <= high {self.high}")
        if self.dist == "loguniform" and not self.low > 0:
            raise ConfigError(f"{where}: loguniform needs low > 0, got {self.low}")
        if self.dist == "normal" and not self.std >= 0:
            raise ConfigError(f"{where}: std must be >= 0, got {self.std}")
        if self.dist == "tilt" and not 0 <= self.max_deg < 90:
            raise ConfigError(f"{where}: max_deg must lie in [0, 90), got {self.max_deg}")
        if self.dist == "tilt" and self.vector is not None and (len(self.vector) != 3 or not any(self.vector)):
            raise ConfigError(f"{where}: vector (the nominal direction) must be a non-zero 3-vector, got {self.vector}")


@dataclass
class DomainConfig:
    """sim: simulated data as it is (object particles with correspondences, all parameters public).
    real: the measured-domain stand-in (sim/generate/measured.py): parameters drawn from `prior`
    and hidden in label files, the object seen through `observe`'s depth cameras."""
    profile: str = "sim"
    prior: dict[str, PriorSpec] = field(default_factory=dict)  # "<instance>.<param>" or "observe.<...>" -> dist
    observe: ObserverConfig = field(default_factory=ObserverConfig)
    labels: str = ""  # folder of label files; "" = <out>_labels (never inside the data root)
    # real: dotted config keys left out of the data file's `config` attribute (the full config is in
    # the labels); a sealed benchmark also hides e.g. "envs" (which effects exist says which is hidden)
    hide: list[str] = field(default_factory=lambda: ["domain.prior"])
    object_source: str = "dense"  # real: what the cameras see: dense (all MPM particles) | observed (env object particles)
    # real: the key of the hidden draws (sim/generate/sealed.py); "" = drawn once per labels folder
    # and stored there. Never written to the data folder; set it only to reproduce a sealed dataset
    secret: str = ""

    def validate(self) -> None:
        if self.profile not in PROFILES:
            raise ConfigError(f"domain.profile {self.profile!r}: choose one of {', '.join(PROFILES)}")
        if self.object_source not in ("dense", "observed"):
            raise ConfigError(f"domain.object_source {self.object_source!r}: choose dense or observed")
        for name, spec in self.prior.items():
            spec.validate(f"domain.prior.{name}")
            if not re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)+", name):
                raise ConfigError(f"domain.prior: key {name!r} must be '<instance>.<param>' or 'observe.<...>'")
        if self.prior and self.profile != "real":
            raise ConfigError("domain.prior is only used by the real profile (set domain.profile: real)")
        if self.profile == "real":
            self.observe.validate("domain.observe")


@dataclass
class GenerateConfig:
    out: str = "runs/data"
    hands: list[str] = field(default_factory=lambda: ["ability"])
    tasks: list[str] = field(default_factory=lambda: ["plasticine"])
    episodes: int = 100  # per hand and task
    seed: int = 0
    batch: int = 4  # scenes per env
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    envs: dict[str, dict[str, Any]] = field(default_factory=dict)  # task -> env config (optional `preset:` file)
    # module:function(task, hand, batch, section) -> Env, or path/file.py:function. This is code that
    # runs (imported in every worker): a preset from someone else can execute anything; read it first
    env_factory: str = "crosshand.sim.generate.envs:crosshand_env"
    domain: DomainConfig = field(default_factory=DomainConfig)
    backend: str = "ray"
    workers: int = 0  # processes; 0 = all CPU cores (ray) / 1 (local)
    ray_address: str = ""  # "" = a local Ray instance; else join this cluster ("auto", "ray://host:10001")
    arch: str = "cpu"  # taichi arch in each worker: cpu | cuda | gpu
    gpus_per_worker: float = 0.0  # Ray GPU share per worker process (set with arch cuda)
    compression: Optional[str] = None  # h5 datasets: None | gzip | lzf
    verify_existing: bool = False  # on resume, open every finished file and redo the ones that fail
    progress: bool = True

    def validate(self) -> None:
        if not self.out:
            raise ConfigError("out: the dataset root must be set")
        if not self.hands or not self.tasks:
            raise ConfigError("hands and tasks must each list at least one entry")
        for key in ("hands", "tasks"):
            vals = getattr(self, key)
            if len(set(vals)) != len(vals):
                raise ConfigError(f"{key}: duplicate entries in {vals}")
        check_hand_uids(list(self.hands))
        for t in self.tasks:
            if not _NAME.match(t):
                raise ConfigError(f"tasks: {t!r} must be letters, digits and '_' (it is part of file names)")
        if self.episodes < 0:
            raise ConfigError(f"episodes must be >= 0, got {self.episodes}")
        if self.batch < 1:
            raise ConfigError(f"batch must be >= 1, got {self.batch}")
        if self.workers < 0:
            raise ConfigError(f"workers must be >= 0, got {self.workers}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend {self.backend!r}: choose one of {', '.join(BACKENDS)}")
        if self.compression not in COMPRESSIONS:
            raise ConfigError(f"compression {self.compression!r}: choose one of {list(COMPRESSIONS)}")
        if ":" not in self.env_factory:
            raise ConfigError(f"env_factory {self.env_factory!r} must be 'module:function'")
        from crosshand.sim.envs import TASKS

        unknown = sorted(set(self.envs) - set(self.tasks) - set(TASKS))  # a preset may cover tasks a run leaves out
        if unknown:
            raise ConfigError(f"envs: sections {unknown} are neither in tasks {self.tasks} nor known tasks {list(TASKS)}")
        self.episode.validate()
        self.domain.validate()


def file_name(uid: str) -> str:
    """A hand uid as used in folder and file names (letters, digits, '_'): procedural/7 ->
    procedural_7. Every tool that maps uids to folders (generate, sweep, evaluate) uses this one
    function, so they agree; check_hand_uids refuses uids that would collide or escape."""
    return re.sub(r"[^A-Za-z0-9_]", "_", uid)


def check_hand_uids(uids: list[str], where: str = "hands") -> None:
    """ConfigError for a uid with a '..' or an absolute path part, an empty one, or two uids that
    map to one folder name."""
    seen: dict[str, str] = {}
    for uid in uids:
        parts = str(uid).replace("\\", "/").split("/")
        if not uid or any(p in ("", ".", "..") for p in parts):
            raise ConfigError(f"{where}: hand uid {uid!r} has an empty, '.' or '..' path part (uids look like "
                              f"'allegro' or 'procedural/7')")
        name = file_name(uid)
        if name in seen:
            raise ConfigError(f"{where}: hand uids {seen[name]!r} and {uid!r} both map to the folder {name!r}")
        seen[name] = uid
