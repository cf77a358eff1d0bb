"""Headless SAPIEN hand: PD tracking, driven wrist, mimic tendons, external wrenches, state round trip."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.frames import axis_angle_to_quat, pose_to_matrix
from crosshand.robots.registry import get_hand
from crosshand.robots.sapien_hand import (ArticulationState, SapienHand, SapienHandConfig, create_headless_scene,
                                inertia_is_physical, link_mass_properties)


def _hand(uid, **cfg):
    scene = create_headless_scene(timestep=1 / 240)
    return scene, SapienHand(scene, get_hand(uid), SapienHandConfig(convex="hull", **cfg))


def test_headless_scene_has_physics_only():
    import sapien

    scene = create_headless_scene()
    assert isinstance(scene.physx_system, sapien.physx.PhysxCpuSystem)
    with pytest.raises(RuntimeError, match="render"):
        scene.render_system  # no renderer, so no Vulkan/GPU needed


def test_pd_drives_track_joint_and_wrist_targets_and_mimic_follows():
    scene, sh = _hand("ability")
    h = sh.hand
    q = h.sample_q(1, seed=4)[0]
    W = pose_to_matrix(np.array([0.05, -0.03, 0.1]), axis_angle_to_quat(np.array([0.0, 0.0, 1.0]), 0.6))
    sh.set_joint_target(q)
    sh.set_wrist_target(W)
    for _ in range(240):
        scene.step()
    np.testing.assert_allclose(sh.joint_q(), q, atol=2e-3)
    np.testing.assert_allclose(sh.wrist_pose(), W, atol=1e-3)
    full = sh.full_joint_q()
    for m in h.mimic:  # fixed tendons keep q_f = m q_l + b while the leaders move
        assert full[m.follower] == pytest.approx(m.multiplier * full[m.leader] + m.offset, abs=2e-3)


def test_external_force_pushes_a_fingertip_and_pd_resists():
    scene, sh = _hand("allegro")
    tip = sh.hand.link_names.index("link_3.0_tip")
    p0 = sh.link_poses()[tip, :3, 3].copy()
    forces = np.zeros((len(sh.hand.link_names), 3))
    forces[tip] = [0.0, 0.0, 2.0]  # N, against the palm-down hand: pushes the fingertip up (+z)
    for _ in range(120):
        sh.apply_link_force_torque(forces, np.zeros_like(forces))
        scene.step()
    dz = sh.link_poses()[tip, 2, 3] - p0[2]
    assert 1e-3 < dz < 0.05  # moves with the force, held back by the PD drive


def test_state_round_trip_reproduces_the_future():
    scene, sh = _hand("xhand")
    h = sh.hand
    sh.set_joint_target(h.sample_q(1, seed=1)[0])
    sh.set_wrist_target(np.array([0.02, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0]))
    for _ in range(20):
        scene.step()
    state = sh.get_state()
    restored = ArticulationState.from_arrays(dict(np.load(_save(state))))
    for _ in range(30):
        scene.step()
    future = sh.link_poses()
    sh.set_joint_target(h.lower)  # disturb targets and positions, then restore
    sh.set_qpos(h.upper)
    sh.set_state(restored)
    np.testing.assert_allclose(sh.get_state().joint_q, state.joint_q, atol=1e-6)
    np.testing.assert_allclose(sh.get_state().joint_target, state.joint_target, atol=1e-6)
    for _ in range(30):
        scene.step()
    np.testing.assert_allclose(sh.link_poses(), future, atol=1e-5)


def _save(state):
    import io

    buf = io.BytesIO()
    np.savez(buf, **state.to_arrays())
    buf.seek(0)
    return buf


def test_inertias_are_physical_and_invalid_ones_recomputed():
    for uid in ("ability", "allegro"):
        h = get_hand(uid)
        sources = {}
        for name in h.link_names:
            mass, frame, moments, src = link_mass_properties(h, name)
            assert mass > 0 and np.all(moments > 0)
            assert moments[0] + moments[1] >= moments[2] * (1 - 1e-6) and moments[1] + moments[2] >= moments[0]
            np.testing.assert_allclose(frame[:3, :3] @ frame[:3, :3].T, np.eye(3), atol=1e-9)
            sources[name] = src
        bad = [n for n in h.link_names if h.urdf.links[n].inertial is not None
               and not inertia_is_physical(h.urdf.links[n].inertial.inertia, h.urdf.links[n].inertial.mass)]
        assert bad and all(sources[n] == "recomputed" for n in bad)


@pytest.mark.slow
def test_coacd_collision_shapes_build_and_hold_a_pose():
    """The production path: CoACD parts (cached after the first run) cooked by PhysX."""
    scene = create_headless_scene()
    sh = SapienHand(scene, get_hand("ability"), SapienHandConfig(convex="coacd"))
    n_convex = sum(type(s).__name__ == "PhysxCollisionShapeConvexMesh"
                   for c in sh.link_order for s in c.get_collision_shapes())
    assert n_convex > 5  # the palm alone splits into several parts
    q = sh.hand.sample_q(1, seed=0)[0]
    sh.set_joint_target(q)
    for _ in range(240):
        scene.step()
    np.testing.assert_allclose(sh.joint_q(), q, atol=5e-3)
