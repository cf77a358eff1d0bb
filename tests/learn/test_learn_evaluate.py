"""Evaluation: baselines in closed form, start frames, aggregation with non-finite values, verdicts."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.evaluate import evaluate_episodes, format_markdown, mean_ci95, summarise
from crosshand.learn.evaluate.baselines import baseline_rollout, contact_onset, follow_displacement
from crosshand.learn.evaluate.episode import start_frames
from crosshand.learn.model import ParticleWorldModel, WorldModelConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(history=0):
    torch.manual_seed(0)
    m = ParticleWorldModel(WorldModelConfig(hidden=8, n_clusters=2, history=history))
    m.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
    return m


def _pushed_line(T=8, v=0.002, gap=0.021, task="push") -> Episode:
    """A hand particle moving at v along x towards a row of object particles; it reaches contact
    (within 1 cm, the default contact distance) after (gap - 0.01) / v steps and then, as a rigid
    pusher, carries the object with it."""
    obj0 = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]])
    hand = np.array([[-gap + v * t, 0.0, 0.0] for t in range(T)])[:, None, :]
    obj = [obj0]
    for t in range(T - 1):
        touching = np.min(np.linalg.norm(obj[-1] - hand[t + 1], axis=1)) <= 0.01
        obj.append(obj[-1] + (np.array([v, 0, 0]) if touching else 0.0))
    return Episode(hand=hand.astype(np.float32), obj=np.asarray(obj, np.float32), hand_disp=np.diff(hand, axis=0).astype(np.float32),
                   domain="sim", embodiment="rod", task=task, has_correspondence=True, name="line.h5", dt=0.05)


def test_mean_ci95_closed_form_and_nonfinite_counted():
    m, h, n = mean_ci95([1.0, 2.0, 3.0, float("nan")])
    # t_{0.975, 2} = 4.302652729911275, std = 1, n = 3
    assert (m, n) == (2.0, 3) and np.isclose(h, 4.302652729911275 / np.sqrt(3))
    assert mean_ci95([5.0]) == (5.0, 0.0, 1)
    s = summarise([1.0, float("inf"), None, 3.0, float("nan")])
    assert (s["mean"], s["n"], s["nonfinite"], s["applicable"]) == (2.0, 2, 2, 4)


def test_baselines_in_closed_form():
    ep = _pushed_line()
    onset = contact_onset(ep)
    # the hand starts 2.1 cm away at 2 mm/step: its next position is within 1 cm from step 5 on
    assert onset == 5
    still = baseline_rollout("nothing_moves", ep, 2, 3)
    np.testing.assert_array_equal(still, np.broadcast_to(ep.obj[2], (3, 3, 3)))
    cv = baseline_rollout("constant_velocity", ep, 6, 1)
    # v_6 = X_6 - X_5, float64 sums of float32 inputs: exact to a few float32 ulps of 2 cm
    np.testing.assert_allclose(cv[0], 2 * ep.obj[6].astype(np.float64) - ep.obj[5], atol=4 * np.finfo(np.float32).eps * 0.03)
    # the follows-hand rule is how this episode was made: its rollout reproduces it
    fol = baseline_rollout("follows_hand", ep, 0, ep.num_frames - 1)
    np.testing.assert_allclose(fol, ep.obj[1:], atol=8 * np.finfo(np.float32).eps * 0.05)
    # deformable rule: only the particle within the contact distance moves, with the hand
    d = follow_displacement(ep.obj[6].astype(np.float64), ep.hand[6].astype(np.float64), ep.hand_disp[6].astype(np.float64),
                            0.01, rigid=False)
    assert np.count_nonzero(d[:, 0]) == 1 and np.isclose(d[0, 0], 0.002)


def test_rollouts_start_at_the_contact_onset():
    ep = _pushed_line(T=20)
    starts = start_frames(ep, first=0, longest=5, contact_distance=0.01)
    assert starts == {"first": 0, "contact_onset": 5, "middle": 7}
    late_ep = _pushed_line(T=30, gap=0.051)
    assert contact_onset(late_ep) == 20
    late = start_frames(late_ep, first=0, longest=12, contact_distance=0.01)
    assert late["contact_onset"] == 17  # clamped so the 12-step rollout fits in 30 frames


def test_evaluation_baselines_match_direct_computation():
    eps = pushing_episodes(3, seed=4, embodiment="bar", spec=PushingSpec(frames=8, box_n=(3, 3, 2)))
    r = evaluate_episodes(_model(), eps, horizons=(2,), emd=True)
    per_ep = [np.mean([((e.obj[t + 1] - e.obj[t]) ** 2).sum(1).mean() for t in range(7)]) for e in eps]
    assert np.isclose(r["groups"]["bar/sim"]["nothing_moves"]["one_step_mse"]["mean"], np.mean(per_ep), rtol=1e-5)
    cv = [np.mean([((e.obj[t + 1] - e.obj[t] - (e.obj[t] - e.obj[t - 1] if t else 0)) ** 2).sum(1).mean()
                   for t in range(7)]) for e in eps]
    assert np.isclose(r["all"]["constant_velocity"]["one_step_mse"]["mean"], np.mean(cv), rtol=1e-5)
    roll = [np.mean([((e.obj[s + 2] - e.obj[s]) ** 2).sum(1).mean() for s in set(row["starts"].values())])
            for e, row in zip(eps, r["episodes"])]
    assert np.isclose(r["all"]["nothing_moves"]["rollout2_mse"]["mean"], np.mean(roll), rtol=1e-5)
    assert r["all"]["model"]["one_step_emd"]["n"] == 3


class _DivergesFarAway(ParticleWorldModel):
    """Predicts NaN for scenes more than 1 m from the origin (a model that blows up on some inputs)."""

    def predict_displacement(self, b):
        d = super().predict_displacement(b)
        return torch.where(b.obj_pos.abs().max() > 1.0, torch.full_like(d, float("nan")), d)


def test_nonfinite_episode_errors_are_counted_shown_and_fail_the_row():
    eps = pushing_episodes(3, seed=1, embodiment="ball", spec=PushingSpec(frames=6, box_n=(3, 3, 2)))
    far = eps[2]
    eps[2] = Episode(hand=far.hand + 5.0, obj=far.obj + 5.0, hand_disp=far.hand_disp, domain="sim", embodiment="ball",
                     task="push", has_correspondence=True, name="far.h5")
    m = _DivergesFarAway(WorldModelConfig(hidden=8, n_clusters=2))
    m.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
    r = evaluate_episodes(m, eps, horizons=(2,), emd=False)
    s = r["all"]["model"]["one_step_mse"]
    assert (s["n"], s["nonfinite"], s["applicable"]) == (2, 1, 3)
    v = r["verdict"]["all"]
    assert not v["ok"] and v["nonfinite"]["one_step_mse"] == 1 and v["nonfinite"]["rollout2_chamfer"] == 1
    md = format_markdown(r)
    assert "FAIL: non-finite" in md and "NaN/inf in 1/3" in md
    assert r["all"]["nothing_moves"]["one_step_mse"]["nonfinite"] == 0


def test_losing_rows_are_marked():
    eps = pushing_episodes(2, seed=3, embodiment="ball", spec=PushingSpec(frames=6, box_n=(3, 3, 2)))
    r = evaluate_episodes(_model(), eps, horizons=(2,), emd=False)  # untrained: loses to following the hand
    v = r["verdict"]["ball/sim"]
    assert "follows_hand" in v["loses_to"]["one_step_mse"]
    model_row = next(line for line in format_markdown(r).splitlines() if line.startswith("| model"))
    assert model_row.startswith("| model ✗") and "n/a" in model_row  # EMD off: not applicable, not failed
    measured = pushing_episodes(2, seed=3, embodiment="ball", domain="real", spec=PushingSpec(frames=6, box_n=(3, 3, 2)))
    rm = evaluate_episodes(_model(), measured, horizons=(2,), emd=False)
    assert rm["all"]["model"]["one_step_mse"]["applicable"] == 0 and "one_step_mse" not in rm["verdict"]["all"]["nonfinite"]
