"""Training loop, checkpoints, resume and evaluation on toy pushing data."""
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

from crosshand.core.errors import SchemaError
from crosshand.learn.checkpoint import load_world_model, read_checkpoint
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes, write_pushing_dataset
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.trainer import train
from crosshand.core.paths import REPO_ROOT
from support.tolerance import rounding_atol

ROOT = REPO_ROOT
SPEC = PushingSpec(box_n=(3, 3, 2))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(run_dir, epochs=10, steps=20, **kw) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=32, pre_steps=2, cluster_steps=1, post_steps=1),
                      run_dir=str(run_dir), progress=False, cpu_threads=1, early_stopping_patience=0, **kw)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size, cfg.optim.lr = epochs, steps, 16, 3e-3
    cfg.eval.emd, cfg.eval.horizons = False, [3]
    return cfg


def test_brief_training_beats_nothing_moves_on_held_out_episodes(tmp_path):
    eps = pushing_episodes(30, seed=0, embodiment="ball", spec=SPEC)
    res = train(_cfg(tmp_path / "run"), episodes_by_source=[eps])
    a = res.eval["all"]
    assert a["model"]["one_step_mse"]["n"] >= 4  # held-out episodes
    held_out = {r["episode"] for r in res.eval["episodes"]}
    assert held_out.isdisjoint({e.name for e in res_train_episodes(tmp_path / "run")})
    # a wide margin: less than half the error of predicting no motion, one step and over a rollout
    assert a["model"]["one_step_mse"]["mean"] < 0.5 * a["nothing_moves"]["one_step_mse"]["mean"]
    assert a["model"]["rollout3_mse"]["mean"] < 0.5 * a["nothing_moves"]["rollout3_mse"]["mean"]
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == list(range(10)) and rows[-1]["val_loss"] < rows[0]["val_loss"]
    assert (tmp_path / "run" / "loss_curves.png").stat().st_size > 1000


def res_train_episodes(run_dir):
    payload = read_checkpoint(Path(run_dir) / "checkpoints" / "best.pt")
    return [type("E", (), {"name": n}) for n in payload["dataset"].get("train_episode_names", [])]


def test_interrupted_training_resumes_to_the_same_weights(tmp_path):
    eps = pushing_episodes(12, seed=1, embodiment="ball", spec=SPEC)
    straight = train(_cfg(tmp_path / "a", epochs=4, steps=3, final_eval=False), episodes_by_source=[eps])
    first = train(_cfg(tmp_path / "b", epochs=2, steps=3, final_eval=False), episodes_by_source=[eps])
    assert first.resumed_from_epoch is None
    wrong = read_checkpoint(first.last_checkpoint)["state_dict"]  # 2 epochs fewer: what a lost resume gives
    resumed = train(_cfg(tmp_path / "b", epochs=4, steps=3, final_eval=False), episodes_by_source=[eps])
    assert resumed.resumed_from_epoch == 1
    wa = read_checkpoint(straight.last_checkpoint)["state_dict"]
    wb = read_checkpoint(resumed.last_checkpoint)["state_dict"]
    # the resumed run restores weights, optimiser moments and schedule bit for bit and replays the same
    # batches, but the two processes need not fuse or order float32 operations alike: each of the
    # 12 AdamW steps is a chain of ~4 roundings (moments, sqrt, division, update) of values of the
    # weights' size, so n_ops = 48 at the largest weight's magnitude
    for k in wa:
        if not wa[k].is_floating_point():
            continue
        atol = rounding_atol(np.float32, float(wa[k].abs().max()) + 1e-12, 48)
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=atol)
    far = max(float((wa[k] - wrong[k]).abs().max()) for k in wa if wa[k].is_floating_point())
    assert far > 100 * rounding_atol(np.float32, 1.0, 48)  # a missed resume would fail the bound
    rows = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [0, 1, 2, 3]


def _write_toy(root, n=16):
    write_pushing_dataset(Path(root) / "sim", n, "ball", "sim", seed=0, spec=SPEC)


def test_killed_cli_run_resumes(tmp_path):
    _write_toy(tmp_path / "data")
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "crosshand.cli", "train", "--config", str(ROOT / "configs/learn/tiny.yaml"),
           f"data.sources=[{{path: {tmp_path / 'data' / 'sim'}, domain: sim}}]", f"run_dir={run}",
           "optim.epochs=40", "optim.steps_per_epoch=2", "progress=false", "final_eval=false"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    last = run / "checkpoints" / "last.pt"
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None:
        if last.is_file() and read_checkpoint(last)["training_state"]["epoch"] >= 1:
            break
        time.sleep(0.2)
    assert p.poll() is None, "training finished before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    killed_at = read_checkpoint(last)["training_state"]["epoch"]
    assert killed_at < 39
    # the same run with more epochs (a resume may change optim.epochs, nothing else of the config)
    out = subprocess.run(cmd[:-4] + ["optim.epochs=" + str(killed_at + 3), "optim.steps_per_epoch=2", "progress=false",
                                     "final_eval=false"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[0])
    assert summary["resumed_from_epoch"] == killed_at
    epochs = [json.loads(x)["epoch"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert epochs == list(range(killed_at + 3))


def test_checkpoint_loads_in_a_fresh_process_without_configs(tmp_path):
    eps = pushing_episodes(8, seed=2, embodiment="ball", spec=SPEC)
    res = train(_cfg(tmp_path / "run", epochs=1, steps=2, final_eval=False), episodes_by_source=[eps])
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(res.best_checkpoint.read_bytes())
    payload = read_checkpoint(ckpt)
    for key in ("model_config", "feature_spec", "stats", "train_config", "dataset", "code_version", "state_dict"):
        assert payload[key], key
    assert payload["train_config"]["optim"]["lr"] == 3e-3
    ep = eps[0]
    np.save(tmp_path / "obj.npy", ep.obj[3])
    np.save(tmp_path / "hand.npy", ep.hand[3])
    np.save(tmp_path / "disp.npy", ep.hand_disp[3])
    code = (
        "import numpy as np, torch, sys\n"
        "from crosshand.learn.checkpoint import load_world_model\n"
        "from crosshand.learn.model import ParticleBatch\n"
        "m = load_world_model('model.pt')\n"
        "o, h, d = (torch.from_numpy(np.load(f, allow_pickle=False)) for f in ('obj.npy', 'hand.npy', 'disp.npy'))\n"
        "b = ParticleBatch(o, torch.zeros(len(o), dtype=torch.long), h, d, torch.zeros(len(h), dtype=torch.long), 1)\n"
        "np.save('pred.npy', m.step(b).detach().numpy())\n"
        "print(sorted(k for k in sys.modules if k.startswith('crosshand.core.config')))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    m = load_world_model(ckpt)
    from crosshand.learn.model import ParticleBatch

    b = ParticleBatch(torch.from_numpy(ep.obj[3]), torch.zeros(ep.obj.shape[1], dtype=torch.long), torch.from_numpy(ep.hand[3]),
                      torch.from_numpy(ep.hand_disp[3]), torch.zeros(ep.hand.shape[1], dtype=torch.long), 1)
    np.testing.assert_allclose(np.load(tmp_path / "pred.npy", allow_pickle=False), m.step(b).detach().numpy(), rtol=1e-6, atol=1e-9)
    assert m.stats() == payload["stats"]


def test_broken_checkpoints_are_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(SchemaError, match="not a readable checkpoint"):
        load_world_model(bad)
    torch.save({"format": "something.else"}, tmp_path / "other.pt")
    with pytest.raises(SchemaError, match="not a crosshand world-model checkpoint"):
        load_world_model(tmp_path / "other.pt")


def test_train_cli_reports_bad_config_cleanly(capsys):
    from crosshand import cli

    rc = cli.main(["train", "--config", str(ROOT / "configs/learn/tiny.yaml"), "optim.lr=-1"])
    err = capsys.readouterr().err
    assert rc == 1 and "optim.lr must be > 0" in err and "Traceback" not in err
    rc = cli.main(["train", "--config", str(ROOT / "configs/learn/tiny.yaml"), "model.radius_objekt=0.1"])
    assert rc == 1 and "radius_objekt" in capsys.readouterr().err


def test_early_stopping_and_rerun_of_a_stopped_run(tmp_path):
    eps = pushing_episodes(8, seed=5, embodiment="ball", spec=SPEC)
    cfg = _cfg(tmp_path / "run", epochs=10, steps=1, final_eval=False, min_delta=0.5)
    cfg.early_stopping_patience, cfg.optim.lr = 2, 1e-9  # no epoch can improve by 50%
    res = train(cfg, episodes_by_source=[eps])
    assert res.stopped_early and res.epochs_run == 3
    again = train(cfg, episodes_by_source=[eps])  # resumes into a finished run: nothing more to train
    assert again.epochs_run == 3 and again.resumed_from_epoch == 2


def test_evaluate_cli_writes_tables(tmp_path, capsys):
    from crosshand import cli
    from crosshand.commands import evaluate as evaluate_cmd

    write_pushing_dataset(tmp_path / "data", 3, "fork", "sim", seed=1, spec=PushingSpec(frames=5, box_n=(3, 3, 2)))
    eps = pushing_episodes(6, seed=2, embodiment="ball", spec=SPEC)
    res = train(_cfg(tmp_path / "run", epochs=1, steps=1, final_eval=False), episodes_by_source=[eps])
    rc = evaluate_cmd.main(["--checkpoint", str(res.best_checkpoint), "--data", str(tmp_path / "data"),
                            "--horizons", "2", "--out", str(tmp_path / "ev"), "--no-progress"])
    assert rc == 0
    ev = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert list(ev["groups"]) == ["fork/sim"] and ev["all"]["model"]["rollout2_emd"]["n"] == 3
    md = (tmp_path / "ev" / "eval.md").read_text()
    assert "fork/sim" in md and "constant_velocity" in md and "follows_hand" in md
    (tmp_path / "afile").write_text("x")
    rc = cli.main(["evaluate", "--checkpoint", str(res.best_checkpoint), "--data", str(tmp_path / "data"),
                   "--out", str(tmp_path / "afile")])
    assert rc == 1 and "is a file" in capsys.readouterr().err and (tmp_path / "afile").read_text() == "x"


def test_kept_epoch_checkpoints_are_each_epochs_weights(tmp_path):
    """keep_epoch_checkpoints: one model-only checkpoint per epoch, the last one the weights of
    last.pt (bitwise: the same tensors written twice); off, none is written; it may change on a
    resume (an output option), and RunPaths.clear removes the kept ones with the run."""
    from crosshand.learn.train.run_dir import RunPaths

    eps = pushing_episodes(12, seed=1, embodiment="ball", spec=SPEC)
    res = train(_cfg(tmp_path / "a", epochs=3, steps=2, final_eval=False, keep_epoch_checkpoints=True),
                episodes_by_source=[eps])
    paths = RunPaths(tmp_path / "a")
    kept = paths.epoch_checkpoints()
    assert [e for e, _ in kept] == [0, 1, 2] and kept[0][1].name == "epoch_000.pt"
    last = read_checkpoint(res.last_checkpoint)["state_dict"]
    final = read_checkpoint(kept[-1][1])["state_dict"]
    first = read_checkpoint(kept[0][1])["state_dict"]
    assert all(torch.equal(last[k], final[k]) for k in last)
    assert any(not torch.equal(last[k], first[k]) for k in last if last[k].is_floating_point())
    assert read_checkpoint(kept[0][1]).get("training_state") is None  # model only: no resume point
    load_world_model(kept[1][1])  # an evaluable model
    # off: nothing kept; switched on for a resume: the epochs run after it are kept
    train(_cfg(tmp_path / "b", epochs=2, steps=2, final_eval=False), episodes_by_source=[eps])
    assert RunPaths(tmp_path / "b").epoch_checkpoints() == []
    train(_cfg(tmp_path / "b", epochs=3, steps=2, final_eval=False, keep_epoch_checkpoints=True),
          episodes_by_source=[eps])
    assert [e for e, _ in RunPaths(tmp_path / "b").epoch_checkpoints()] == [2]
    paths.clear()
    assert paths.epoch_checkpoints() == [] and not paths.last.exists()
