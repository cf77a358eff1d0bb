"""Planning costs: closed forms, the Sinkhorn EMD against the exact assignment, box pose fits."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.plan.costs import (BoxPoseCost, ChamferCost, SinkhornEMDCost, TablePenalty, chamfer_np, exact_emd,
                                  fit_planar_pose)
from crosshand.plan.motion import HandMotion


def _grid(n=5, spacing=0.01):
    g = np.stack(np.meshgrid(*(np.arange(n) * spacing,) * 3, indexing="ij"), -1).reshape(-1, 3)
    return g


def test_chamfer_and_emd_of_a_small_translation():
    # shifting a grid of spacing 1 cm by d = 2 mm along x: every nearest neighbour is the shifted copy
    # (d < spacing / 2), so Chamfer = 2 d and the optimal assignment is the shift, EMD = d
    y = _grid()
    d = 0.002
    x = y + [d, 0, 0]
    perm = np.random.default_rng(0).permutation(len(x))
    c = ChamferCost()(torch.as_tensor(x[perm][None]), y)
    assert float(c[0]) == pytest.approx(2 * d, rel=1e-6)
    assert chamfer_np(x, y) == pytest.approx(2 * d, rel=1e-9)
    assert exact_emd(x[perm], y) == pytest.approx(d, rel=1e-9)


def test_sinkhorn_emd_approaches_the_exact_emd():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 0.05, (120, 3))
    y = rng.uniform(0, 0.05, (120, 3)) + [0.01, 0, 0]
    exact = exact_emd(x, y)
    approx = float(SinkhornEMDCost(blur=0.0005, scaling=0.9)(torch.as_tensor(x[None]), y)[0])
    # the debiased divergence reads low at a finite blur (8 % measured here at 0.5 mm): 15 % allowed,
    # far less than the gap to a wrong cost (Chamfer of these clouds is ~2x the EMD)
    assert approx == pytest.approx(exact, rel=0.15) and approx < exact * 1.01
    # and it ranks like the exact EMD: clouds further off cost more
    shifts = [0.0, 0.005, 0.01, 0.02]
    ours = SinkhornEMDCost(blur=0.0005, scaling=0.9)(torch.as_tensor(np.stack([x + [s, 0, 0] for s in shifts])), y)
    exacts = [exact_emd(x + [s, 0, 0], y) for s in shifts]
    np.testing.assert_array_equal(np.argsort(ours.numpy()), np.argsort(exacts))


def test_box_pose_fit_and_cost():
    from types import SimpleNamespace

    ref = np.random.default_rng(2).uniform(-0.03, 0.03, (64, 3))
    ref[:, 2] += 0.03
    yaw, t = 0.7, np.array([0.05, -0.02, 0.0])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pts = ref @ R.T + t
    cen, est = fit_planar_pose(torch.as_tensor(pts[None]), torch.as_tensor(ref))
    assert float(est[0]) == pytest.approx(yaw, abs=1e-12)
    np.testing.assert_allclose(cen[0].numpy(), (ref.mean(0) @ R.T + t)[:2], atol=1e-15)
    target = SimpleNamespace(reference_points=ref, yaw=yaw - 0.1, centroid_xy=lambda: (ref.mean(0) @ R.T + t)[:2] + [0.003, 0.004])
    cost = BoxPoseCost(yaw_weight=0.05)(torch.as_tensor(pts[None]), target)
    assert float(cost[0]) == pytest.approx(0.005 + 0.05 * 0.1, rel=1e-9)


def test_table_penalty_is_the_deepest_particle():
    X = torch.zeros(2, 3, 4, 3)
    X[..., 2] = 0.05
    X[1, 2, 3, 2] = -0.004
    X[1, 1, 0, 2] = -0.001
    m = HandMotion(q=np.zeros((2, 3, 1)), wrist=np.zeros((2, 3, 4, 4)), choice=np.zeros((2, 1), int),
                   params=np.zeros((2, 1, 2)), names=("PalmPress",), steps_per_primitive=2, hand_particles=X)
    np.testing.assert_allclose(TablePenalty(weight=10.0)(m).numpy(), [0.0, 0.04], atol=1e-7)
    np.testing.assert_allclose(TablePenalty(weight=1.0, margin=0.01)(m).numpy(), [0.0, 0.014], atol=1e-7)
