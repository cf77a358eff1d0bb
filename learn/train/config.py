"""The typed config tree of `crosshand train` (YAML presets in configs/learn/)."""
from __future__ import annotations

from dataclasses import dataclass, field

from crosshand.core.errors import ConfigError
from crosshand.learn.data.mixture import DataConfig
from crosshand.learn.model.particle_model import WorldModelConfig
from crosshand.learn.train.lr_schedule import check_schedule

NO_CORR_LOSSES = ("chamfer", "sinkhorn")


@dataclass
class OptimConfig:
    lr: float = 1e-3
    weight_decay: float = 0.0
    batch_size: int = 32          # scenes per optimiser step and process (effective batch: x world size under DDP)
    epochs: int = 50
    steps_per_epoch: int = 0      # 0: epoch_size // batch_size (rounded up)
    lr_decay: float = 1.0         # multiplicative learning-rate decay per epoch (lr_schedule exponential)
    lr_schedule: str = "exponential"  # exponential (lr_decay per epoch) | cosine | linear: from lr at the
                                      # first step to lr x lr_floor after the run's last (learn/train/lr_schedule.py)
    lr_floor: float = 0.0         # cosine / linear: the final rate as a fraction of lr
    grad_clip: float = 1.0        # max gradient norm (0: off)
    scale_lr: bool = False        # DDP: linear scaling rule, effective lr = lr x world size (off: lr as given)


@dataclass
class LossConfig:
    no_correspondence: str = "sinkhorn"  # measured data: chamfer | sinkhorn (squared distances, normalised units)
    sinkhorn_eps: float = 0.0            # entropic blur in normalised squared units; 0: automatic
    unroll: int = 1                      # K > 1: multi-step loss, the mean of K one-step losses along the
                                         # model's own K-step rollout (learn/train/objective.py); simulated and
                                         # measured data (measured: the observed clouds of t+1..t+K)
    first_step_weight: float = 1.0       # unroll > 1: weight of the first (one-step) loss against each later
                                         # step's (1: the plain mean; learn/train/objective.py)
    unroll_after: float = 0.0            # unroll > 1: curriculum, the first fraction of the run's optimiser
                                         # steps trains the one-step loss only, the unrolled loss after it
                                         # (0: unrolled from the start; learn/train/objective.py)
    clean_one_step_weight: float = 0.0   # > 0: adds this weight x the one-step loss of the window without
                                         # input noise to the (unrolled) loss: DPI-Net's plain objective
                                         # alongside ours (learn/train/objective.py)
    sampling_debias: bool = False        # measured clouds: subtract the pull of the sparse sampling itself from
                                         # the set-distance loss, estimated on a second, disjoint draw of frame t
                                         # (a control variate; learn/train/objective.py); needs
                                         # data.resample_points > 0 and twice that many points per frame


@dataclass
class EvalConfig:
    horizons: list[int] = field(default_factory=lambda: [5, 10])  # rollout steps scored (learn/evaluate)
    emd: bool = True               # exact EMD (Hungarian) in the final evaluation
    max_episodes: int = 0          # 0: all validation episodes
    contact_distance: float = 0.01  # m, contact of the follows-hand baseline (learn/evaluate/baselines.py)


@dataclass
class TrainConfig:
    data: DataConfig = field(default_factory=DataConfig)
    model: WorldModelConfig = field(default_factory=WorldModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    run_dir: str = "runs/world_model"
    device: str = "auto"           # auto | cpu | cuda | cuda:N
    amp: bool = True               # bfloat16 autocast on CUDA (ignored on CPU)
    cpu_threads: int = 0           # torch intra-op threads on CPU (0: torch's default); 1 on shared machines
    seed: int = 0
    early_stopping_patience: int = 10  # epochs without validation improvement before stopping (0: off)
    min_delta: float = 0.0         # relative improvement that counts
    select_on: str = "auto"        # best checkpoint by: auto (target domain: measured Chamfer [m] when the run
                                   # has measured validation data, else the loss) | loss | <domain>_<metric> |
                                   # [<domain>_]rollout<H>_<mse|chamfer>: the validation episodes' H-step
                                   # rollout error as the evaluation reports it, after every epoch
                                   # (learn/train/rollout_selection.py)
    resume: bool = True            # continue from run_dir/checkpoints/last.pt when it exists
    init_from: str = ""            # a checkpoint whose weights (and normalisation) a new run starts from: a
                                   # fine-tune with a fresh optimiser; its model config must be this one
                                   # (learn/train/warm_start.py); "" trains from scratch
    progress: bool = True          # rich progress bar
    final_eval: bool = True        # evaluate the best checkpoint on the validation episodes at the end
    keep_epoch_checkpoints: bool = False  # also keep every epoch's weights as checkpoints/epoch_NNN.pt (model
                                          # only): a learning curve of any metric can be scored afterwards

    def validate(self) -> None:
        self.data.validate()
        try:
            self.model.validate()
        except ValueError as e:
            raise ConfigError(str(e)) from None
        if self.loss.unroll < 1:
            raise ConfigError(f"loss.unroll must be >= 1 (1: one-step loss), got {self.loss.unroll}")
        if not self.loss.first_step_weight > 0:
            raise ConfigError(f"loss.first_step_weight must be > 0, got {self.loss.first_step_weight}")
        if not 0.0 <= self.loss.unroll_after < 1.0:
            raise ConfigError(f"loss.unroll_after is a fraction of the run in [0, 1), got {self.loss.unroll_after}")
        if not self.loss.clean_one_step_weight >= 0:
            raise ConfigError(f"loss.clean_one_step_weight must be >= 0, got {self.loss.clean_one_step_weight}")
        if self.loss.no_correspondence not in NO_CORR_LOSSES:
            raise ConfigError(f"loss.no_correspondence {self.loss.no_correspondence!r}; known: {', '.join(NO_CORR_LOSSES)}")
        if self.optim.batch_size < 1 or self.optim.epochs < 1:
            raise ConfigError("optim.batch_size and optim.epochs must be >= 1")
        if not self.optim.lr > 0:
            raise ConfigError(f"optim.lr must be > 0, got {self.optim.lr}")
        check_schedule(self.optim.lr_schedule, self.optim.lr_floor, self.optim.lr_decay)
        if self.model.history and self.data.history < self.model.history:
            raise ConfigError(f"model.history={self.model.history} needs data.history >= {self.model.history}")
        if not self.eval.horizons or min(self.eval.horizons) < 1:
            raise ConfigError(f"eval.horizons must be a non-empty list of steps >= 1, got {self.eval.horizons}")
        if not (self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:")):
            raise ConfigError(f"device {self.device!r}; known: auto, cpu, cuda, cuda:N")
