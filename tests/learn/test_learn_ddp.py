"""Data-parallel training (torch DDP, gloo on CPU processes, launched by torchrun); the sweeps'
placement of trials on fake GPUs is in test_learn_sweep.py (one Ray instance for its Ray tests). Two processes must take the optimiser steps of one process with the
effective batch, to float tolerance; a test that would pass with un-synchronised ranks, wrongly
sharded data, gradients summed instead of averaged or per-rank validation metrics fails here."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from crosshand.core.config import load_config
from crosshand.core.errors import ConfigError
from crosshand.learn.checkpoint import load_world_model, read_checkpoint, save_checkpoint
from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.distributed import effective_hyperparameters, process_device, unused_parameters
from crosshand.learn.train.trainer import train
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT
TINY = ROOT / "configs/learn/tiny.yaml"
SPEC = PushingSpec(box_n=(3, 3, 2))
pytestmark = pytest.mark.usefixtures("one_torch_thread")
# the val/train metrics that must agree between N processes and one (they are all-reduced)
SHARED_METRICS = ("train_loss", "grad_norm", "val_windows", "val_loss", "val_mse_m2", "val_chamfer_m",
                  "val_sim_mse_m2", "lr")


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ddp_data")
    write_pushing_dataset(root / "sim", 12, "ball", "sim", seed=0, spec=SPEC)
    return root / "sim"


def _overrides(data: Path, run: Path, batch: int, epochs: int, steps: int) -> list[str]:
    return [f"data.sources=[{{path: {data}, domain: sim}}]", f"run_dir={run}", f"optim.batch_size={batch}",
            f"optim.epochs={epochs}", f"optim.steps_per_epoch={steps}", "progress=false", "final_eval=false"]


def _train_here(data: Path, run: Path, batch: int, epochs: int, steps: int):
    return train(load_config(TrainConfig, str(TINY), _overrides(data, run, batch, epochs, steps)))


def _torchrun(nproc: int, overrides: list[str]) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={nproc}",
            "-m", "crosshand.cli", "train", "--config", str(TINY), *overrides]


def _env() -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", NCCL_NVLS_ENABLE="0")


def _rows(run: Path) -> dict[int, dict]:
    return {r["epoch"]: r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines())}


def _assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = read_checkpoint(a)["state_dict"], read_checkpoint(b)["state_dict"]
    assert sorted(wa) == sorted(wb) and not any(k.startswith("module.") for k in wb)
    for k in wa:
        torch.testing.assert_close(wb[k], wa[k], rtol=1e-4, atol=2e-5, msg=k)


def _assert_same_metrics(one: dict, two: dict) -> None:
    for key in SHARED_METRICS:
        np.testing.assert_allclose(two[key], one[key], rtol=1e-4, err_msg=key)


def test_two_processes_take_the_steps_of_one_process_with_the_effective_batch(toy_data, tmp_path):
    """1 process, batch 16, 3 epochs  ==  1 process, batch 16, epoch 0, then resumed by 2 processes
    with batch 8 each for epochs 1-2 (a one-device checkpoint resumes under DDP); the 2-process
    checkpoint loads in a fresh process without a process group and predicts the same."""
    one, two = tmp_path / "one", tmp_path / "two"
    _train_here(toy_data, one, batch=16, epochs=3, steps=3)
    _train_here(toy_data, two, batch=16, epochs=1, steps=3)
    out = subprocess.run(_torchrun(2, _overrides(toy_data, two, batch=8, epochs=3, steps=3)), cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout.strip().splitlines()[0])
    assert summary["resumed_from_epoch"] == 0 and summary["world_size"] == 2
    assert summary["effective_batch_size"] == 16 and summary["effective_lr"] == 0.003
    _assert_same_weights(one / "checkpoints/last.pt", two / "checkpoints/last.pt")
    r1, r2 = _rows(one), _rows(two)
    assert sorted(r2) == [0, 1, 2] and [r2[e]["world_size"] for e in (0, 1, 2)] == [1, 2, 2]
    for epoch in (1, 2):
        _assert_same_metrics(r1[epoch], r2[epoch])
        assert r2[epoch]["effective_batch_size"] == 16
    par = read_checkpoint(two / "checkpoints/last.pt")["parallel"]
    assert par["world_size"] == 2 and par["resumed_from_world_size"] == 1 and par["backend"] == "gloo"
    assert par["per_process_batch_size"] == 8 and par["find_unused_parameters"] is False
    # the resolved config says it in a comment and still loads as a config
    text = (two / "config.yaml").read_text()
    assert "effective batch 16 (8 per process x 2)" in text
    assert load_config(TrainConfig, str(two / "config.yaml")).optim.batch_size == 8

    code = ("import numpy as np, torch, torch.distributed as dist\n"
            "from crosshand.learn.checkpoint import load_world_model\n"
            "from crosshand.learn.data.episodes import expand_paths, load_episode\n"
            "from crosshand.learn.model import ParticleBatch\n"
            "import sys\n"
            "ep = load_episode(expand_paths(sys.argv[2])[0])\n"
            "o, h, d = (torch.from_numpy(x[2]) for x in (ep.obj, ep.hand, ep.hand_disp))\n"
            "b = ParticleBatch(o, torch.zeros(len(o), dtype=torch.long), h, d, torch.zeros(len(h), dtype=torch.long), 1)\n"
            "assert not dist.is_initialized()\n"
            "np.save(sys.argv[3], load_world_model(sys.argv[1]).step(b).detach().numpy())\n")
    pred = tmp_path / "pred.npy"
    out = subprocess.run([sys.executable, "-c", code, str(two / "checkpoints/last.pt"), str(toy_data), str(pred)],
                         cwd=tmp_path, env=dict(_env(), PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.model import ParticleBatch

    ep = load_episode(expand_paths(str(toy_data))[0])
    o, h, d = (torch.from_numpy(x[2]) for x in (ep.obj, ep.hand, ep.hand_disp))
    b = ParticleBatch(o, torch.zeros(len(o), dtype=torch.long), h, d, torch.zeros(len(h), dtype=torch.long), 1)
    ref = load_world_model(one / "checkpoints/last.pt").step(b).detach().numpy()
    moved = np.abs(ref - ep.obj[2]).max()
    assert moved > 0 and np.abs(np.load(pred, allow_pickle=False) - ref).max() < 1e-3 * moved


@pytest.mark.gpu
def test_two_gpus_with_nccl_take_the_steps_of_one_gpu(toy_data, tmp_path):
    """The same check on CUDA: 2 processes on 2 GPUs (NCCL, NVLS off) against 1 GPU with the
    effective batch; float32 (no AMP), looser tolerance for CUDA's atomic scatter sums."""
    if torch.cuda.device_count() < 2:
        pytest.skip("needs 2 GPUs")
    one, two = tmp_path / "one", tmp_path / "two"
    cuda = ["device=cuda", "amp=false"]
    out = subprocess.run([sys.executable, "-m", "crosshand.cli", "train", "--config", str(TINY),
                          *_overrides(toy_data, one, batch=16, epochs=3, steps=3), *cuda], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    out = subprocess.run(_torchrun(2, _overrides(toy_data, two, batch=8, epochs=3, steps=3) + cuda), cwd=ROOT,
                         env=_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    par = read_checkpoint(two / "checkpoints/last.pt")["parallel"]
    assert par["backend"] == "nccl" and par["world_size"] == 2
    wa, wb = (read_checkpoint(r / "checkpoints/last.pt")["state_dict"] for r in (one, two))
    for k in wa:
        torch.testing.assert_close(wb[k], wa[k], rtol=1e-3, atol=1e-4, msg=k)
    for epoch in range(3):
        for key in ("train_loss", "grad_norm", "val_loss"):
            np.testing.assert_allclose(_rows(two)[epoch][key], _rows(one)[epoch][key], rtol=1e-3, err_msg=key)


def _descendants(pid: int) -> list[int]:
    """Processes below pid (torchrun starts its workers in sessions of their own)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out, frontier = [], [pid]
    while frontier:
        kids = [c for c, p in parent.items() if p in frontier]
        out += kids
        frontier = kids
    return out


def _wait_dead(pid: int, timeout: float = 20.0) -> None:
    """Until pid is gone or a zombie (an orphan is reaped by init, not by us)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return
        if state in ("Z", "X"):
            return
        time.sleep(0.05)
    raise AssertionError(f"process {pid} still runs after SIGKILL")


def test_killed_two_process_run_resumes_to_the_one_process_weights(toy_data, tmp_path):
    """`crosshand train --nproc 2` from scratch (rank 0's initial weights broadcast), every process
    SIGKILLed after an epoch's checkpoint, rerun: resumes from that epoch and ends with the weights
    of an uninterrupted one-process run with the effective batch."""
    run = tmp_path / "two"
    cmd = [sys.executable, "-m", "crosshand.cli", "train", "--nproc", "2", "--config", str(TINY),
           *_overrides(toy_data, run, batch=8, epochs=40, steps=2)]
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    last = run / "checkpoints" / "last.pt"
    deadline = time.time() + 180
    while time.time() < deadline and p.poll() is None:
        if last.is_file() and read_checkpoint(last)["training_state"]["epoch"] >= 1:
            break
        time.sleep(0.1)
    assert p.poll() is None, "training finished before it could be killed: " + p.stderr.read().decode()[-2000:]
    procs = _descendants(p.pid)
    assert len(procs) >= 2  # the two workers
    for pid in procs + [p.pid]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait()
    for pid in procs:
        _wait_dead(pid)
    killed_at = read_checkpoint(last)["training_state"]["epoch"]
    assert 1 <= killed_at < 39
    end = killed_at + 2
    cmd = cmd[:cmd.index("--config") + 2] + _overrides(toy_data, run, batch=8, epochs=end, steps=2)
    out = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout.strip().splitlines()[0])
    assert summary["resumed_from_epoch"] == killed_at and summary["world_size"] == 2
    assert sorted(_rows(run)) == list(range(end))
    one = tmp_path / "one"
    _train_here(toy_data, one, batch=16, epochs=end, steps=2)
    _assert_same_weights(one / "checkpoints/last.pt", last)
    for epoch in range(end):
        _assert_same_metrics(_rows(one)[epoch], _rows(run)[epoch])


def test_checkpoint_of_a_ddp_model_has_plain_keys_and_prefixed_weights_load(tmp_path):
    import torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel as DDP

    from crosshand.learn.model import ParticleWorldModel, WorldModelConfig

    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    try:
        m = ParticleWorldModel(WorldModelConfig(hidden=8, n_clusters=2))
        m.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
        ddp = DDP(m)
        path = save_checkpoint(tmp_path / "a.pt", ddp, {"note": "ddp"})
        payload = read_checkpoint(path)
        assert sorted(payload["state_dict"]) == sorted(m.state_dict())
        payload["state_dict"] = {k: v.clone() for k, v in ddp.state_dict().items()}  # as a wrapper saves it
        assert all(k.startswith("module.") for k in payload["state_dict"])
        torch.save(payload, tmp_path / "b.pt")
    finally:
        dist.destroy_process_group()
    loaded = load_world_model(tmp_path / "b.pt")
    for k, v in m.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v, rtol=0, atol=0)
    assert loaded.stats() == m.stats()


def test_unused_parameter_probe_names_them_and_leaves_no_trace():
    class Net(torch.nn.Module):
        def __init__(self, skip: bool):
            super().__init__()
            self.a, self.b, self.skip = torch.nn.Linear(3, 3), torch.nn.Linear(3, 1), skip

        def forward(self, x):
            return self.a(x).sum() if self.skip else self.b(self.a(x)).sum()

    x = torch.randn(4, 3)
    net = Net(skip=True)
    torch.manual_seed(7)
    expected_next = torch.rand(3)
    torch.manual_seed(7)
    assert unused_parameters(net, lambda m: m(x) + torch.rand(()) * 0) == ["b.weight", "b.bias"]
    torch.testing.assert_close(torch.rand(3), expected_next)  # the probe's RNG draw was undone
    assert all(p.grad is None for p in net.parameters())
    assert unused_parameters(Net(skip=False), lambda m: m(x)) == []


def test_effective_batch_and_learning_rate():
    assert effective_hyperparameters(16, 1e-3, 4, scale_lr=False) == {
        "world_size": 4, "per_process_batch_size": 16, "effective_batch_size": 64, "base_lr": 1e-3,
        "scale_lr": False, "effective_lr": 1e-3}
    assert effective_hyperparameters(16, 1e-3, 4, scale_lr=True)["effective_lr"] == 4e-3
    assert effective_hyperparameters(16, 1e-3, 1, scale_lr=True)["effective_lr"] == 1e-3


def test_process_devices():
    assert process_device("cpu", 1, 2) == torch.device("cpu")
    if not torch.cuda.is_available():
        assert process_device("auto", 1, 2) == torch.device("cpu")
        with pytest.raises(ConfigError, match="CUDA is not available"):
            process_device("cuda", 0, 2)
    else:
        assert process_device("auto", 0, 2) == torch.device("cuda", 0)
        with pytest.raises(ConfigError, match="cuda:LOCAL_RANK"):
            process_device("cuda:1", 0, 2)


def test_nproc_option_becomes_a_torchrun_command():
    from crosshand.commands.train import _without_nproc, torchrun_command

    argv = ["--nproc", "4", "--config", "c.yaml", "optim.lr=1e-3", "--nproc=4"]
    assert _without_nproc(argv) == ["--config", "c.yaml", "optim.lr=1e-3"]
    cmd = torchrun_command(4, _without_nproc(argv))
    assert cmd[1:6] == ["-m", "torch.distributed.run", "--standalone", "--nproc-per-node=4", "-m"]
    assert cmd[6:] == ["crosshand.cli", "train", "--config", "c.yaml", "optim.lr=1e-3"]


def test_gpu_sweep_refuses_a_cpu_training_config():
    from crosshand.learn.sweep.config import SweepConfig, TrialResources
    from crosshand.learn.sweep.trials import check_trial_devices, enumerate_trials

    cfg = SweepConfig(hands=["ball", "bar"], base_config=str(TINY), resources=TrialResources(cpus=1, gpus=1))
    trials = enumerate_trials(cfg)
    with pytest.raises(ConfigError, match="device=cpu"):
        check_trial_devices(cfg, trials)
    cfg.base_overrides = ["device=auto"]
    check_trial_devices(cfg, trials)
    with pytest.raises(ConfigError, match="one device"):
        SweepConfig(hands=["ball", "bar"], resources=TrialResources(gpus=2)).validate()
