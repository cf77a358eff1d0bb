"""bench/acceptance.py: a stopped acceptance run resumes each model's training where it stopped."""
from __future__ import annotations

import json
import shutil
import types

import numpy as np
import pytest
import torch

from crosshand.learn.checkpoint import read_checkpoint
from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset
from support.bench_script import load_bench_script

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# the push preset made small enough for a test; everything else (base, contact rule, schedule) as it is
SMALL = ["model.hidden=16", "model.pre_steps=1", "model.cluster_steps=1", "model.post_steps=1", "model.n_clusters=2",
         "loss.unroll=1", "select_on=loss", "cpu_threads=1"]


def _args(data, work, epochs=3):
    return types.SimpleNamespace(data=str(data), device="cpu", batch=4, epochs=epochs, steps=2 * epochs, seed=0,
                                 curve=False, hand_points=0, models=[], variant=[["small", *SMALL]], work=str(work))


def _epochs(run) -> list[int]:
    return [json.loads(x)["epoch"] for x in (run / "metrics.jsonl").read_text().splitlines()]


def test_a_stopped_training_resumes_after_its_last_epoch_and_a_finished_one_is_not_retrained(tmp_path, monkeypatch):
    import crosshand.learn.train.trainer as trainer
    from crosshand.learn.train.trainer import TrainingInterrupted

    a = load_bench_script("acceptance")
    for hand in ("ball", "bar"):
        write_pushing_dataset(tmp_path / "data", 6, hand, "sim", seed=0, spec=PushingSpec(box_n=(3, 3, 2)))
    args, hands = _args(tmp_path / "data", tmp_path / "work"), ["ball", "bar"]
    straight, _, _ = a.train_one("push", "small", hands, _args(tmp_path / "data", tmp_path / "straight"), tmp_path / "straight")

    record = trainer._record

    def stop_after_epoch_1(run, epoch, *rest):  # the kill of a cut-off session, right after epoch 1's checkpoint
        record(run, epoch, *rest)
        if epoch == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(trainer, "_record", stop_after_epoch_1)
    with pytest.raises(TrainingInterrupted):
        a.train_one("push", "small", hands, args, tmp_path / "work")
    monkeypatch.setattr(trainer, "_record", record)
    res, _, _ = a.train_one("push", "small", hands, args, tmp_path / "work")  # the same command again
    assert res.resumed_from_epoch == 1 and _epochs(res.run_dir) == [0, 1, 2]
    assert res.run_dir.name == straight.run_dir.name  # the folder is named by model, hands and seed only
    # the resumed run ends where the uninterrupted one does: same batches, restored optimiser and schedule
    # (the trainer's resume test bounds the float32 reordering at 48 roundings; 6 AdamW steps here, 24)
    wa, wb = (read_checkpoint(r.last_checkpoint)["state_dict"] for r in (straight, res))
    for k in wa:
        if wa[k].is_floating_point():
            atol = 24 * float(np.finfo(np.float32).eps) * (float(wa[k].abs().max()) + 1e-12)
            torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=atol)
    # a finished training is not trained again (the acceptance run that stopped in its next model)
    before = (res.run_dir / "checkpoints" / "best.pt").read_bytes()
    again, _, _ = a.train_one("push", "small", hands, args, tmp_path / "work")
    assert again.resumed_from_epoch == 2 and _epochs(again.run_dir) == [0, 1, 2]
    assert (again.run_dir / "checkpoints" / "best.pt").read_bytes() == before
    # a work folder copied elsewhere resumes there (run_dir is not part of what makes a run another run)
    shutil.copytree(tmp_path / "work", tmp_path / "moved")
    moved, _, _ = a.train_one("push", "small", hands, _args(tmp_path / "data", tmp_path / "moved", epochs=4),
                              tmp_path / "moved")
    assert moved.resumed_from_epoch == 2 and _epochs(moved.run_dir) == [0, 1, 2, 3]


def test_the_table_says_which_train_times_are_a_resumed_share():
    a = load_bench_script("acceptance")
    stat = {"mean": 1.0, "ci95": 0.1, "n": 4, "nonfinite": 0, "applicable": 4}
    preds = {label: {k: dict(stat) for k, _ in a.COLUMNS} for label in ("ours", "DPI-Net config", "nothing moves")}
    results = {"machine": "cpu", "runs": {"push/b": {"train_hands": ["a"], "train_s": {"ours": 12.0, "DPI-Net config": 30.0},
                                                     "resumed": {"DPI-Net config": 0},
                                                     "eval": {"episodes": 4, "first_frame": 1, "predictors": preds}}}}
    args = types.SimpleNamespace(data="d", hands=["a", "b"], steps=300, epochs=3, batch=8, seed=0, hand_points=64)
    md = a.markdown(results, args, ["bench/acceptance.py"])
    assert "| 12 s |" in md and "| 30 s (resumed after epoch 0: this process only) |" in md
