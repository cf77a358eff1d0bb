"""Batched FK: agrees with SAPIEN, expands mimic joints, moves particles rigidly, has gradients."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.frames import axis_angle_to_quat, pose_to_matrix
from crosshand.robots.registry import get_hand
from support.tolerance import rounding_atol

HANDS = ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"]


def _random_wrists(n, seed):
    rng = np.random.default_rng(seed)
    return np.stack([pose_to_matrix(rng.normal(size=3) * 0.3, axis_angle_to_quat(rng.normal(size=3), rng.uniform(-3, 3)))
                     for _ in range(n)])


@pytest.mark.parametrize("uid", HANDS)
def test_fk_link_poses_match_sapien(uid):
    from crosshand.robots.sapien_hand import SapienHand, SapienHandConfig, create_headless_scene

    h = get_hand(uid)
    sh = SapienHand(create_headless_scene(), h, SapienHandConfig(convex="hull"))
    q, W = h.sample_q(4, seed=11), _random_wrists(4, seed=12)
    T_fk = h.kinematics("cpu", "float64").link_poses(torch.tensor(q), torch.tensor(W)).numpy()  # [B, L, 4, 4]
    for b in range(len(q)):
        sh.set_qpos(q[b], W[b])
        T_sp = sh.link_poses()
        assert np.abs(T_sp[:, :3, 3] - T_fk[b, :, :3, 3]).max() < 1e-5  # m
        assert np.abs(T_sp[:, :3, :3] - T_fk[b, :, :3, :3]).max() < 1e-5
        np.testing.assert_allclose(sh.joint_q(), q[b], atol=1e-6)
        np.testing.assert_allclose(sh.wrist_pose(), W[b], atol=1e-5)


def test_fk_follows_mimic_rule():
    """The relative pose of a follower's child link shows the angle m * q_leader + offset."""
    h = get_hand("ability")
    kin = h.kinematics("cpu", "float64")
    q = torch.tensor(h.sample_q(8, seed=3))
    T = kin.link_poses(q).numpy()
    for m in h.mimic:
        j = h.urdf.joints[m.follower]
        a, b = h.link_names.index(j.parent), h.link_names.index(j.child)
        rel = np.linalg.inv(j.origin) @ np.linalg.inv(T[:, a]) @ T[:, b]  # = rotation about the joint axis z
        angle = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
        leader = q[:, h.joint_names.index(m.leader)].numpy()
        expected = np.angle(np.exp(1j * (m.multiplier * leader + m.offset)))
        np.testing.assert_allclose(angle, expected, atol=1e-9)


@pytest.mark.parametrize("uid", ["allegro", "shadow_no_forearm"])
def test_particles_are_rigid_per_link_and_equal_the_link_transform(uid):
    h = get_hand(uid)
    kin = h.kinematics("cpu", "float64")
    p = h.particles()
    q, W = torch.tensor(h.sample_q(3, seed=5)), torch.tensor(_random_wrists(3, seed=6))
    T, X = kin.forward(q, W)  # [B, L, 4, 4], [B, Ne, 3]
    X0 = kin.particles(torch.tensor(h.rest_q)[None])[0].numpy()
    pts = p.points.astype(np.float64)
    for b in range(3):
        naive = np.concatenate([pts[p.link_ids == l] @ T[b, l, :3, :3].numpy().T + T[b, l, :3, 3].numpy()
                                for l in range(len(h.link_names)) if np.any(p.link_ids == l)])
        order = np.concatenate([np.flatnonzero(p.link_ids == l) for l in range(len(h.link_names))])
        np.testing.assert_allclose(X[b].numpy()[order], naive, atol=1e-12)
        for l in np.unique(p.link_ids):
            sel = p.link_ids == l
            d = np.linalg.norm(X[b].numpy()[sel][:, None] - X[b].numpy()[sel][None], axis=-1)
            d0 = np.linalg.norm(X0[sel][:, None] - X0[sel][None], axis=-1)
            assert np.abs(d - d0).max() < 1e-9


def test_batched_equals_one_by_one_and_float32_close_to_float64():
    h = get_hand("xhand")
    q, W = h.sample_q(5, seed=1), _random_wrists(5, seed=2)
    k64, k32 = h.kinematics("cpu", "float64"), h.kinematics("cpu", "float32")
    batched = k64.particles(torch.tensor(q), torch.tensor(W))
    single = torch.cat([k64.particles(torch.tensor(q[i:i + 1]), torch.tensor(W[i:i + 1])) for i in range(5)])
    torch.testing.assert_close(batched, single, rtol=0, atol=1e-12)
    wrist7 = torch.tensor(np.concatenate([W[:, :3, 3], np.stack([axis_angle_to_quat(*_axis_angle(R)) for R in W[:, :3, :3]])], 1))
    torch.testing.assert_close(k64.particles(torch.tensor(q), wrist7), batched, rtol=0, atol=1e-9)
    assert (k32.particles(torch.tensor(q), torch.tensor(W)).double() - batched).abs().max() < 2e-6
    chunked = k64.particles_from_link_poses(k64.link_poses_lb(torch.tensor(q), torch.tensor(W)), max_chunk_elems=1)
    # Chunking lets BLAS pick another summation order for the 3-term rotate-and-add of each particle
    # (n_ops ~ 4 roundings of coordinates of <= 0.3 m): float64 rounding, ~1e-16 m (measured 5.6e-17).
    torch.testing.assert_close(chunked, batched, rtol=0, atol=rounding_atol(np.float64, 0.3, 4))


def _axis_angle(R):
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(R).as_rotvec()
    return rv / np.linalg.norm(rv), np.linalg.norm(rv)


def test_gradients_match_finite_differences():
    h = get_hand("ability")
    kin = h.kinematics("cpu", "float64")
    q = torch.tensor(h.sample_q(2, seed=9) * 0.9 + 0.05 * (h.lower + h.upper), requires_grad=True)
    w = torch.tensor([[0.1, 0.0, 0.2, 0.9, 0.1, 0.3, 0.2]] * 2, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(2, kin.particle_arrays()[0].shape[0], 3, dtype=torch.float64,
                          generator=torch.Generator().manual_seed(0))
    loss = (kin.particles(q, w) * weights).sum()
    gq, gw = torch.autograd.grad(loss, (q, w))
    assert torch.isfinite(gq).all() and gq.abs().sum() > 0 and gw.abs().sum() > 0
    eps = 1e-6
    for i in range(h.dof):
        dq = torch.zeros_like(q)
        dq[:, i] = eps
        with torch.no_grad():
            fd = ((kin.particles(q + dq, w) - kin.particles(q - dq, w)) * weights).sum() / (2 * eps)
        assert float(gq[:, i].sum()) == pytest.approx(float(fd), rel=1e-5, abs=1e-7)
    dw = torch.zeros_like(w)
    dw[:, 0] = eps
    with torch.no_grad():
        fd = ((kin.particles(q, w + dw) - kin.particles(q, w - dw)) * weights).sum() / (2 * eps)
    assert float(gw[:, 0].sum()) == pytest.approx(float(fd), rel=1e-6)


def test_bad_shapes_are_rejected():
    kin = get_hand("ability").kinematics("cpu", "float32")
    with pytest.raises(ValueError, match=r"q must be \[B, 6\]"):
        kin.particles(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="wrist pose"):
        kin.particles(torch.zeros(2, 6), torch.zeros(2, 6))


@pytest.mark.gpu
def test_cuda_fk_matches_cpu():
    h = get_hand("shadow_no_forearm")
    q, W = h.sample_q(64, seed=2), _random_wrists(64, seed=3)
    cpu = h.kinematics("cpu", "float64").particles(torch.tensor(q), torch.tensor(W))
    gpu = h.kinematics("cuda", "float64").particles(torch.tensor(q), torch.tensor(W))
    torch.testing.assert_close(gpu.cpu(), cpu, rtol=0, atol=1e-9)
    qg = torch.tensor(q, device="cuda", dtype=torch.float32, requires_grad=True)
    h.kinematics("cuda", "float32").particles(qg).sum().backward()
    assert torch.isfinite(qg.grad).all() and qg.grad.abs().sum() > 0
