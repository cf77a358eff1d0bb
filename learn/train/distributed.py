"""Data-parallel training across processes: torch DDP launched by torchrun.

    torchrun --nproc-per-node N -m crosshand.cli train --config configs/learn/<preset>.yaml [a.b=c ...]
    crosshand train --nproc N --config ...        # the same: spawns torchrun itself

The process group is initialised from torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK,
MASTER_ADDR, MASTER_PORT): backend NCCL when the run trains on CUDA (each process on
cuda:LOCAL_RANK), gloo on CPU. NCCL_NVLS_ENABLE=0 is set before the group exists: NVLink
multicast (NVLS) stays off on every host (it needs a fabric manager setup the lent machines lack
and buys nothing at this model size).

What the trainer does with N processes (learn/train/trainer.py):

* each optimiser step, rank r takes rows r::N of the epoch order (learn/data/mixture.py), a batch
  of optim.batch_size scenes; DDP averages the gradients, and the per-rank loss is the mean over
  its scenes, so the averaged gradient is the gradient of the mean over all N x batch_size scenes:
  the **effective batch** is optim.batch_size x N, and N processes take the same steps as one
  process with that batch (tests/test_learn_ddp.py checks this to float tolerance);
* the **effective learning rate** is optim.lr, unless optim.scale_lr (off by default) applies the
  linear scaling rule lr x N (Goyal et al. 2017) for runs that keep the per-process batch fixed;
* validation windows are split r::N, each rank sums its metrics and counts, and an all_reduce gives
  every rank the metrics of the whole validation set (equal to one process's on the same data);
* the early-stopping decision is broadcast from rank 0 so the ranks leave the loop together;
* only rank 0 writes files (atomically); checkpoints hold the unwrapped weights (no ``module.``
  prefix), so they load on one device, and a one-device checkpoint resumes under N processes.
"""
from __future__ import annotations

import datetime
import os
from dataclasses import dataclass
from typing import Callable

import torch

from crosshand.core.errors import ConfigError


def set_nccl_env() -> None:
    """Keep NVLink multicast off for every NCCL communicator this process (and its children) create."""
    os.environ["NCCL_NVLS_ENABLE"] = "0"


def launched_by_torchrun() -> bool:
    """True inside a process that torchrun (torch.distributed.run) started."""
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ and "LOCAL_RANK" in os.environ


@dataclass
class DistContext:
    """This process's place in the run (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str = ""            # "" (no process group), "gloo" or "nccl"
    device: torch.device = torch.device("cpu")

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def process_device(device: str, local_rank: int, world_size: int) -> torch.device:
    """The device of one process: cuda:LOCAL_RANK when the config trains on CUDA, else the CPU."""
    cuda = torch.cuda.is_available()
    if device == "cpu" or (device == "auto" and not cuda):
        return torch.device("cpu")
    if not cuda:
        raise ConfigError(f"device={device!r} but CUDA is not available on this machine (use device=cpu)")
    if world_size > 1 and device.startswith("cuda:"):
        raise ConfigError(f"device={device!r} names one GPU, but under torchrun each process takes "
                          f"cuda:LOCAL_RANK: use device=cuda or device=auto")
    if world_size == 1:
        return torch.device(device if device.startswith("cuda:") else "cuda")
    if local_rank >= torch.cuda.device_count():
        raise ConfigError(f"LOCAL_RANK={local_rank} but this host has {torch.cuda.device_count()} visible GPUs: "
                          f"start at most that many processes per node")
    return torch.device("cuda", local_rank)


def init_from_env(device: str = "auto", timeout_s: float = 1800.0) -> DistContext:
    """Join the process group torchrun set up (a one-process context without torchrun)."""
    if not launched_by_torchrun():
        return DistContext(device=process_device(device, 0, 1))
    import torch.distributed as dist

    set_nccl_env()
    rank, world, local = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ["LOCAL_RANK"])
    dev = process_device(device, local, world)
    backend = "nccl" if dev.type == "cuda" else "gloo"
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        kw = {"device_id": dev} if dev.type == "cuda" else {}
        dist.init_process_group(backend=backend, timeout=datetime.timedelta(seconds=timeout_s), **kw)
    return DistContext(rank=rank, world_size=world, local_rank=local, backend=backend, device=dev)


def shutdown(ctx: DistContext) -> None:
    if ctx.backend:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


# ---- collectives that are no-ops in one process -------------------------------------------------
def _comm_device(ctx: DistContext) -> torch.device:
    return ctx.device if ctx.backend == "nccl" else torch.device("cpu")


def all_reduce_sum(ctx: DistContext, values: torch.Tensor) -> torch.Tensor:
    """Sum of a float64 vector over the ranks (the vector itself in one process)."""
    if not ctx.distributed:
        return values
    import torch.distributed as dist

    t = values.to(_comm_device(ctx), torch.float64).clone()
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.cpu()


def broadcast_from_main(ctx: DistContext, values: list[float]) -> list[float]:
    """Rank 0's values on every rank (float64; exact for flags, counters and losses)."""
    if not ctx.distributed:
        return list(values)
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64, device=_comm_device(ctx))
    dist.broadcast(t, src=0)
    return t.cpu().tolist()


def min_max(ctx: DistContext, value: float) -> tuple[float, float]:
    """(min, max) of one number over the ranks: a consistency check (e.g. the resumed epoch)."""
    if not ctx.distributed:
        return value, value
    import torch.distributed as dist

    t = torch.tensor([value, -value], dtype=torch.float64, device=_comm_device(ctx))
    dist.all_reduce(t, op=dist.ReduceOp.MIN)
    return float(t[0]), float(-t[1])


# ---- the DDP wrap ---------------------------------------------------------------------------------
def unused_parameters(model: torch.nn.Module, loss_fn: Callable[[torch.nn.Module], torch.Tensor]) -> list[str]:
    """Names of the parameters one forward/backward leaves without a gradient.

    Which modules the network calls is fixed by its config (e.g. pre_steps=0 or cluster_steps=0
    build a propagator that is never called); an empty relation set still yields zero gradients,
    not none, so one probe batch decides for every batch. The probe leaves no gradients and the
    global RNG state as it found them.
    """
    cpu_rng = torch.random.get_rng_state()
    cuda_rng = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None
    try:
        model.zero_grad(set_to_none=True)
        loss_fn(model).backward()
        names = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    finally:
        model.zero_grad(set_to_none=True)
        torch.random.set_rng_state(cpu_rng)
        if cuda_rng is not None:
            torch.cuda.set_rng_state_all(cuda_rng)
    return names


def ddp_wrapper(ctx: DistContext, find_unused: bool) -> Callable[[torch.nn.Module], torch.nn.Module]:
    """model -> DistributedDataParallel(model) for this process (parameters and buffers are
    broadcast from rank 0 when wrapped, so every rank starts from rank 0's weights)."""
    from torch.nn.parallel import DistributedDataParallel as DDP

    def wrap(model: torch.nn.Module) -> torch.nn.Module:
        if ctx.device.type == "cuda":
            return DDP(model, device_ids=[ctx.device.index], output_device=ctx.device.index,
                       find_unused_parameters=find_unused)
        return DDP(model, find_unused_parameters=find_unused)

    return wrap


def effective_hyperparameters(batch_size: int, lr: float, world_size: int, scale_lr: bool) -> dict:
    """What one optimiser step of the run means, stated in metrics, summary and checkpoints."""
    return {"world_size": world_size, "per_process_batch_size": batch_size,
            "effective_batch_size": batch_size * world_size, "base_lr": lr, "scale_lr": bool(scale_lr),
            "effective_lr": lr * world_size if scale_lr else lr}
