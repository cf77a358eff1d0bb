"""The evaluation's pushed-out-of-the-hand baseline: closed forms on a box, rigid objects only."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.learn.data.episodes import Episode
from crosshand.learn.evaluate import evaluate_episodes, format_markdown
from crosshand.learn.evaluate.baselines import applies, baseline_rollout, follow_displacement, pushed_out_displacement
from crosshand.learn.model import ParticleWorldModel, WorldModelConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# a 3 x 3 x 3 box of particles 1 cm apart: faces at x, y, z = 0 and 0.02 m
BOX = np.stack(np.meshgrid(*(np.arange(3) * 0.01,) * 3, indexing="ij"), -1).reshape(-1, 3)
# float64 sums and differences of values below 5 cm: a few roundings of 5e-2 each
ATOL = 8 * np.finfo(np.float64).eps * 0.05
SHELL = 0.01


def _push(hand, disp):
    return pushed_out_displacement(BOX, np.array([hand]), np.array([disp]), SHELL)


def test_one_step_closed_forms_on_a_box():
    # inside the shell (5 mm from the face x = 0) moving 3 mm in: the box moves 3 mm along +x
    np.testing.assert_allclose(_push([-0.005, 0.01, 0.01], [0.003, 0, 0]), np.tile([0.003, 0, 0], (27, 1)), atol=ATOL)
    # entering the shell from 3 cm to 5 mm: only the part inside the shell pushes, 1 cm - 5 mm
    np.testing.assert_allclose(_push([-0.03, 0.01, 0.01], [0.025, 0, 0]), np.tile([0.005, 0, 0], (27, 1)), atol=ATOL)
    # oblique: only the step's part into the face, along its normal
    np.testing.assert_allclose(_push([-0.005, 0.01, 0.01], [0.002, 0.004, 0]), np.tile([0.002, 0, 0], (27, 1)),
                               atol=ATOL)
    # sliding along the face or moving away pushes nothing; the distance rule drags the box along
    assert np.abs(_push([-0.005, 0.01, 0.01], [0, 0.003, 0])).max() == 0
    assert np.abs(_push([-0.005, 0.01, 0.01], [-0.003, 0, 0])).max() == 0
    drag = follow_displacement(BOX, np.array([[-0.005, 0.01, 0.01]]), np.array([[0, 0.003, 0]]), SHELL, rigid=True)
    np.testing.assert_allclose(drag, np.tile([0, 0.003, 0], (27, 1)), atol=ATOL)


def _pushed_box(T=12, v=0.003, start=-0.03, task="push") -> Episode:
    """One hand particle at the middle of face x = 0, 3 cm away, moving +x at v per frame, and the box as
    the push-out rule moves it: the gap closes to the 1 cm shell, then the box goes with the hand, so the box's
    offset at frame t is max(0, v t - (|start| - 1 cm))."""
    t = np.arange(T, dtype=np.float64)
    hand = np.stack([start + v * t, np.full(T, 0.01), np.full(T, 0.01)], 1)[:, None, :]
    offset = np.maximum(0.0, v * t - (abs(start) - SHELL))
    obj = BOX[None] + np.stack([offset, 0 * t, 0 * t], 1)[:, None, :]
    return Episode(hand=hand, obj=obj, hand_disp=np.diff(hand, axis=0), domain="sim", embodiment="rod", task=task,
                   has_correspondence=True, name="box.h5", dt=0.05)


def _model():
    torch.manual_seed(0)
    m = ParticleWorldModel(WorldModelConfig(hidden=8, n_clusters=2))
    m.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
    return m


def test_the_rollout_reproduces_a_box_moved_by_the_rule_and_the_evaluation_scores_it():
    ep = _pushed_box()
    roll = baseline_rollout("pushed_out", ep, 0, ep.num_frames - 1, SHELL)
    # frame 7: the hand has closed the 2 cm to the shell and pushed 1 mm; from then on 3 mm a frame
    np.testing.assert_allclose(roll, ep.obj[1:], atol=ATOL * ep.num_frames)
    assert np.isclose(roll[6, 0, 0] - BOX[0, 0], 0.001, atol=ATOL * 7)
    r = evaluate_episodes(_model(), [ep], horizons=(3,), emd=False)
    mine, drag = r["all"]["pushed_out"], r["all"]["follows_hand"]
    # the one-step and rollout errors of a rule on the episode it made: rounding only, squared
    assert mine["one_step_mse"]["mean"] < (ATOL * ep.num_frames) ** 2 and mine["rollout3_mse"]["mean"] < (ATOL * 12) ** 2
    # the distance rule moves the box the full 3 mm in the step the hand comes within 1 cm (1 mm is right):
    # one window of the 11 (t = 0 .. 10) with a 2 mm error on every particle
    assert np.isclose(drag["one_step_mse"]["mean"], 0.002 ** 2 / 11, rtol=1e-6)
    md = format_markdown(r)
    assert "| pushed_out |" in md and "pushed out of the hand" in md


def test_deformable_and_flat_objects_get_no_pushed_out_value():
    dough = _pushed_box(task="plasticine")
    assert not applies("pushed_out", dough) and applies("follows_hand", dough)
    with pytest.raises(ValueError, match="moves a rigid object"):
        baseline_rollout("pushed_out", dough, 0, 3)
    r = evaluate_episodes(_model(), [dough], horizons=(3,), emd=False)
    s = r["all"]["pushed_out"]
    assert all(s[m]["applicable"] == 0 for m in r["metrics"])
    assert all("pushed_out" not in losers for losers in r["verdict"]["all"]["loses_to"].values())
    row = next(line for line in format_markdown(r).splitlines() if line.startswith("| pushed_out"))
    assert row.count("n/a") == len(r["metrics"])
    flat = _pushed_box()
    flat = Episode(hand=flat.hand, obj=flat.obj[:, :9], hand_disp=flat.hand_disp, domain="sim", embodiment="rod",
                   task="push", has_correspondence=True, name="plate.h5", dt=0.05)  # the x = 0 layer only: a plate
    assert not applies("pushed_out", flat) and applies("pushed_out", _pushed_box())
