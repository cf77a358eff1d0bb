"""Data-parallel scaling: DDP training throughput and sweep trials per hour against one device.

    python bench/ddp.py train                      # CPU: 1 and 2 gloo processes (one per core)
    python bench/ddp.py train --nproc 1 2 4 8      # GPUs: NCCL, one process per GPU (device=auto)
    python bench/ddp.py sweep                      # CPU: trials/hour with 1 and 2 concurrent trials
    python bench/ddp.py sweep --gpus 1 2 4 8       # GPUs: Ray places one trial per GPU
    python bench/ddp.py all --nproc 1 2 4 8 --gpus 1 2 4 8   # both (one command per machine)

train: for each N, the real `crosshand train` under torchrun (N processes, per-process batch
--batch fixed: weak scaling, effective batch N x --batch) on generated pushing data; throughput is
the trainer's own graphs/s (all ranks, optimiser steps only), the median over the epochs after the
first (warm-up). Scaling efficiency = (graphs/s with N) / (N x graphs/s with 1): 1.0 is perfect.

sweep: for each G, a local Ray instance with G GPUs (--gpus; on a machine without CUDA: G CPU
slots) runs --trials-per-slot x G identical short training trials, each asking for one GPU (or one
CPU); trials per hour = trials / wall time. Efficiency = (trials/h with G) / (G x trials/h with 1).

Every line names the device and the backend; NCCL_NVLS_ENABLE=0 is set for every process.
Results also go to --out (JSON) when given. On a shared 2-core CPU machine the numbers measure
the gloo/CPU path only; they say nothing about NCCL on GPUs.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
os.environ["NCCL_NVLS_ENABLE"] = "0"

from torch_device import cpu_model  # noqa: E402  (bench/ is on sys.path just above)


def device_description(cuda: bool) -> str:
    import torch

    if cuda:
        return f"{torch.cuda.device_count()} x {torch.cuda.get_device_name(0)}"
    return f"{cpu_model()}, {os.cpu_count()} cores (CPU processes, no GPU)"


def write_data(root: Path, episodes: int, box: tuple[int, int, int]) -> Path:
    from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset

    write_pushing_dataset(root / "sim", episodes, "ball", "sim", seed=0, spec=PushingSpec(box_n=box))
    return root / "sim"


def train_overrides(a, data: Path, device: str, epochs: int) -> list[str]:
    return [f"data.sources=[{{path: {data}, domain: sim}}]", f"device={device}",
            f"optim.batch_size={a.batch}", f"optim.epochs={epochs}", f"optim.steps_per_epoch={a.steps}",
            f"model.hidden={a.hidden}", "progress=false", "final_eval=false", "resume=false",
            f"cpu_threads={a.threads}", "data.rotate_z=false"]


def bench_train(a, data: Path, work: Path, cuda: bool) -> list[dict]:
    device = "auto" if cuda else "cpu"
    rows = []
    for n in a.nproc:
        run = work / f"train_n{n}"
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={n}",
               "-m", "crosshand.cli", "train", "--config", str(ROOT / a.config), *train_overrides(a, data, device, a.epochs),
               f"run_dir={run}"]
        env = dict(os.environ, OMP_NUM_THREADS=str(a.threads), NCCL_NVLS_ENABLE="0")
        t0 = time.perf_counter()
        out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"torchrun with {n} processes failed:\n{out.stderr[-4000:]}")
        metrics = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        gps = statistics.median(r["graphs_per_s"] for r in metrics[1:]) if len(metrics) > 1 else metrics[0]["graphs_per_s"]
        rows.append({"nproc": n, "backend": "nccl" if cuda else "gloo", "graphs_per_s": gps,
                     "graphs_per_s_per_process": gps / n, "effective_batch": n * a.batch,
                     "wall_s": time.perf_counter() - t0})
    base = next((r["graphs_per_s"] for r in rows if r["nproc"] == 1), None)
    for r in rows:
        r["efficiency"] = r["graphs_per_s"] / (r["nproc"] * base) if base else None
    return rows


def _trial(trial: dict, sweep: dict) -> dict:
    """One short training run (the bench's unit of sweep work); runs inside a Ray worker."""
    from crosshand.core.config import load_config
    from crosshand.learn.train.config import TrainConfig
    from crosshand.learn.train.trainer import train

    cfg = load_config(TrainConfig, sweep["config"], sweep["overrides"] + [f"run_dir={sweep['runs']}/{trial['id']}",
                                                                          f"seed={trial['seed']}"])
    t0 = time.perf_counter()
    res = train(cfg)
    return {"trial": trial, "train_s": time.perf_counter() - t0, "best_val_loss": res.best_val_loss}


def _warm_worker() -> int:
    import crosshand.learn.train.trainer  # noqa: F401  (torch and the learn stack)

    time.sleep(2.0)
    return os.getpid()


def bench_sweep(a, data: Path, work: Path, cuda: bool) -> list[dict]:
    import ray

    from crosshand.learn.sweep.runner import run_trials

    device = "auto" if cuda else "cpu"
    rows = []
    for g in a.gpus:
        out = work / f"sweep_g{g}"
        sweep = {"config": str(ROOT / a.config), "runs": str(out / "runs"),
                 "overrides": train_overrides(a, data, device, a.trial_epochs)}
        trials = [{"id": f"t{i}", "seed": i} for i in range(a.trials_per_slot * g)]
        kw = dict(num_cpus=max(g * a.cpus_per_trial, 1), include_dashboard=False, log_to_driver=False)
        kw["num_gpus"] = g if cuda else 0
        ray.init(**kw)
        try:
            # warm the worker pool (process start, torch import) so the timing is the trials' own; the
            # tasks hold their slot a while, so g distinct workers start
            warm = ray.remote(num_cpus=a.cpus_per_trial, num_gpus=1.0 if cuda else 0.0)(_warm_worker)
            ray.get([warm.remote() for _ in range(g)])
            t0 = time.perf_counter()
            rep = run_trials(trials, _trial, sweep, out, backend="ray", cpus_per_trial=a.cpus_per_trial,
                             gpus_per_trial=1.0 if cuda else 0.0)
            wall = time.perf_counter() - t0
        finally:
            ray.shutdown()
        if rep.failed:
            raise SystemExit(f"sweep bench: trials failed: {rep.failed}")
        placed = [json.loads((out / "results" / f"{t['id']}.json").read_text())["placement"] for t in trials]
        gpu_ids = sorted({i for p in placed for i in p["gpu_ids"]})
        rows.append({"slots": g, "kind": "GPU" if cuda else "CPU", "trials": len(trials), "wall_s": wall,
                     "trials_per_hour": 3600.0 * len(trials) / wall, "gpu_ids_used": gpu_ids})
    base = next((r["trials_per_hour"] for r in rows if r["slots"] == 1), None)
    for r in rows:
        r["efficiency"] = r["trials_per_hour"] / (r["slots"] * base) if base else None
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=["train", "sweep", "all"])
    p.add_argument("--nproc", type=int, nargs="+", default=None, help="process counts (default: 1 2, or 1..GPUs)")
    p.add_argument("--gpus", type=int, nargs="+", default=None, help="sweep slot counts (default: like --nproc)")
    p.add_argument("--config", default="configs/learn/tiny.yaml", help="training preset (model/optim base)")
    p.add_argument("--box", default="8,8,6", help="object particles per axis of the generated scenes")
    p.add_argument("--episodes", type=int, default=24)
    p.add_argument("--batch", type=int, default=32, help="scenes per process and step")
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--steps", type=int, default=20, help="optimiser steps per epoch")
    p.add_argument("--epochs", type=int, default=3, help="epochs per DDP run (the first is warm-up)")
    p.add_argument("--trial-epochs", type=int, default=1, help="epochs of one sweep trial")
    p.add_argument("--trials-per-slot", type=int, default=3)
    p.add_argument("--cpus-per-trial", type=int, default=1)
    p.add_argument("--threads", type=int, default=1, help="torch threads per process")
    p.add_argument("--out", help="write the results as JSON here")
    a = p.parse_args(argv)

    import torch

    cuda = torch.cuda.is_available()
    n_dev = torch.cuda.device_count() if cuda else os.cpu_count() or 1
    default = [n for n in (1, 2, 4, 8) if n <= n_dev] if cuda else [1, min(2, n_dev)]
    a.nproc = a.nproc or sorted(set(default))
    a.gpus = a.gpus or a.nproc
    box = tuple(int(x) for x in a.box.split(","))
    desc = device_description(cuda)
    print(f"device: {desc}; scenes: box {box} per scene, per-process batch {a.batch}, hidden {a.hidden}", flush=True)
    results: dict = {"device": desc, "args": vars(a)}
    with tempfile.TemporaryDirectory(prefix="bench_ddp_") as tmp:
        work = Path(tmp)
        data = write_data(work / "data", a.episodes, box)
        if a.what in ("train", "all"):
            results["train"] = bench_train(a, data, work, cuda)
            for r in results["train"]:
                print(f"train  nproc={r['nproc']} backend={r['backend']} graphs/s={r['graphs_per_s']:.1f} "
                      f"per-process={r['graphs_per_s_per_process']:.1f} efficiency={r['efficiency']:.3f} "
                      f"effective_batch={r['effective_batch']}  [{desc}]", flush=True)
        if a.what in ("sweep", "all"):
            results["sweep"] = bench_sweep(a, data, work, cuda)
            for r in results["sweep"]:
                print(f"sweep  {r['kind']}s={r['slots']} trials={r['trials']} wall={r['wall_s']:.1f}s "
                      f"trials/h={r['trials_per_hour']:.0f} efficiency={r['efficiency']:.3f} "
                      f"gpu_ids={r['gpu_ids_used']}  [{desc}]", flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
