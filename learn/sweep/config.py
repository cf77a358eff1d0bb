"""The typed config of `crosshand sweep` (presets in configs/sweeps/)."""
from __future__ import annotations

from dataclasses import dataclass, field

from crosshand.core.errors import ConfigError

KINDS = ("embodiment_scaling", "cotrain_ratio")
BACKENDS = ("ray", "local")


@dataclass
class TrialResources:
    cpus: float = 1.0   # Ray CPUs reserved per trial
    gpus: float = 0.0   # Ray GPUs per trial: 1 = one trial per GPU; 0.5 / 0.25 pack 2 / 4 small trials per GPU


@dataclass
class SweepConfig:
    kind: str = "embodiment_scaling"     # embodiment_scaling | cotrain_ratio
    base_config: str = "configs/learn/tiny.yaml"  # training preset of every trial
    base_overrides: list[str] = field(default_factory=list)  # dotted overrides for every trial
    out_dir: str = "runs/sweep"
    tasks: list[str] = field(default_factory=lambda: ["push"])
    seeds: list[int] = field(default_factory=lambda: [0])
    # embodiment scaling: data of hand h for task k at data_path.format(task=k, hand=h)
    hands: list[str] = field(default_factory=list)
    targets: list[str] = field(default_factory=list)  # empty: every hand
    data_path: str = "runs/data/sim/{hand}/{task}"
    max_subset_size: int = 0             # 0: up to N-1 other hands
    # sampled subsets (learn/sweep/subsets.py), for pools too large for every subset: non-empty, the
    # training sizes x; per size, subsets_per_size distinct subsets drawn (seeded by subset_seed) from the
    # pool = the hands that are not targets + train_pool, the same subsets for every target
    subset_sizes: list[int] = field(default_factory=list)
    subsets_per_size: int = 3
    subset_seed: int = 0
    train_pool: list[str] = field(default_factory=list)  # hands trained on, never targets (procedural/<seed>)
    # co-training ratio: sim:real amounts, evaluated on held-out real episodes
    sim_path: str = "runs/data/sim/*/{task}"
    real_path: str = "runs/data/real/*/{task}"
    ratios: list[float] = field(default_factory=lambda: [0.0, 0.25, 0.5, 1.0, 2.0, 4.0])
    include_sim_only: bool = True        # also train on simulation alone (the paper's worst case)
    # evaluation of each trial
    eval_horizons: list[int] = field(default_factory=lambda: [5, 10])  # rollout steps scored
    eval_emd: bool = False               # exact EMD per window is O(N^3): off by default in sweeps
    eval_first_frame: int = 0            # rollouts and one-step windows from this frame on (at least the
                                         # model's history): e.g. past the hand's approach, where nothing moves
    # reduced size for CPUs: each episode keeps this many of its hand particles (farthest point sampling
    # on its first frame, the same particles in every frame), in training and evaluation alike; 0: all
    hand_points: int = 0
    # measured clouds scored on this many of their points per frame (reduce.subsample_measured); 0: all.
    # The model's cost grows with the points: on this 2-core CPU a 1000-point evaluation of 8 episodes
    # took longer than the trial's training
    eval_points: int = 0
    # trials that train on the same hands (the same task and seed) share one training run: with N hands,
    # 2^N - 1 trainings instead of N (2^(N-1) + 1) (the "all" model is one model for every target, the
    # target-only model of a is a one-hand model of every other target). Serial backend only: two Ray
    # trials would train one run folder at once
    share_training: bool = False
    metric: str = ""                     # plotted metric; "": one_step_mse (scaling) / one_step_chamfer (co-training)
    # execution
    backend: str = "ray"                 # ray | local (serial, in-process: same trial function)
    ray_address: str = ""                # "": a local Ray instance; else a cluster address
    num_cpus: int = 0                    # local Ray instance size (0: all cores)
    num_gpus: int = -1                   # GPUs of the local Ray instance (-1: all it detects)
    resources: TrialResources = field(default_factory=TrialResources)

    def validate(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"sweep kind {self.kind!r}; known: {', '.join(KINDS)}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"sweep backend {self.backend!r}; known: {', '.join(BACKENDS)}")
        if not self.tasks or not self.seeds:
            raise ConfigError("sweep tasks and seeds must not be empty")
        if self.kind == "embodiment_scaling":
            if len(self.hands) + len(self.train_pool) < 2:
                raise ConfigError(f"embodiment_scaling needs at least 2 hands, got {self.hands}")
            self._validate_sampled()
            unknown = set(self.targets) - set(self.hands)
            if unknown:
                raise ConfigError(f"sweep targets {sorted(unknown)} are not in hands {self.hands}")
            if len(set(self.hands)) != len(self.hands):
                raise ConfigError(f"sweep hands has duplicates: {self.hands}")
            from crosshand.sim.generate.config import check_hand_uids

            check_hand_uids(list(self.hands), "sweep hands")
        else:
            if any(r < 0 for r in self.ratios) or not self.ratios:
                raise ConfigError(f"sweep ratios must be a non-empty list of values >= 0, got {self.ratios}")
        if min(self.eval_first_frame, self.hand_points, self.eval_points) < 0:
            raise ConfigError(f"sweep eval_first_frame, hand_points and eval_points must be >= 0, got "
                              f"{self.eval_first_frame}, {self.hand_points}, {self.eval_points}")
        if self.share_training and self.backend != "local":
            raise ConfigError("sweep share_training needs backend=local: concurrent Ray trials that share a "
                              "training run would train one run folder at once")
        if self.resources.cpus < 0 or self.resources.gpus < 0:
            raise ConfigError("sweep resources must be >= 0")
        g = self.resources.gpus
        if g > 1:
            raise ConfigError(f"sweep resources.gpus={g:g}: a trial trains on one device; several GPUs per trial "
                              f"would sit idle (use 1, or a fraction to pack trials)")

    def _validate_sampled(self) -> None:
        from crosshand.learn.sweep.subsets import subset_pool

        if not self.subset_sizes:
            if self.train_pool:
                raise ConfigError("sweep train_pool needs subset_sizes (the sampled-subset mode): every subset "
                                  "of a pool of training-only hands is too many trials")
            return
        if not self.hands:
            raise ConfigError("sweep hands is empty: the targets are hands (train_pool only trains)")
        in_both = [h for h in self.train_pool if h in (self.targets or self.hands)]
        if in_both:
            raise ConfigError(f"sweep train_pool holds target hand(s) {in_both}: a training-only hand is never "
                              f"evaluated, and a target's own episodes must not train its 'other hands' models")
        if set(self.train_pool) & set(self.hands) or len(set(self.train_pool)) != len(self.train_pool):
            raise ConfigError(f"sweep train_pool {self.train_pool} repeats a hand (of itself or of hands "
                              f"{self.hands}): each hand once")
        from crosshand.sim.generate.config import check_hand_uids

        check_hand_uids(list(self.hands) + list(self.train_pool), "sweep hands and train_pool")
        if self.max_subset_size:
            raise ConfigError("sweep max_subset_size bounds the every-subset mode; with subset_sizes list the "
                              "sizes instead")
        if self.subsets_per_size < 1 or self.subset_seed < 0:
            raise ConfigError(f"sweep subsets_per_size must be >= 1 and subset_seed >= 0, got "
                              f"{self.subsets_per_size}, {self.subset_seed}")
        pool = subset_pool(self)
        bad = [x for x in self.subset_sizes if not 1 <= x <= len(pool)]
        if bad:
            raise ConfigError(f"sweep subset_sizes {bad} outside 1..{len(pool)}: the pool (hands that are not "
                              f"targets, and train_pool) holds {len(pool)} hand(s) {pool}")
        if len(set(self.subset_sizes)) != len(self.subset_sizes):
            raise ConfigError(f"sweep subset_sizes has duplicates: {self.subset_sizes}")

    def plotted_metric(self) -> str:
        return self.metric or ("one_step_mse" if self.kind == "embodiment_scaling" else "one_step_chamfer")
