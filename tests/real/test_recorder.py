"""Capture -> h5 episode of domain `real`: round trip, content, refusals."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from crosshand.core.errors import ConfigError
from crosshand.core.io import episode_path, read_episode, validate_episode, write_episode
from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth
from crosshand.real.perception.cloud import chamfer
from crosshand.real.recorder import Capture, RecorderConfig, build_episode
from crosshand.real.perception.rig import rig_from_observer
from crosshand.sim.envs.config import DoughConfig
from crosshand.sim.envs.dough import sample_dough
from crosshand.sim.observe import ring_cameras
from support.real_scenes import ball_union_surface

RADIUS = 0.003


def _dough(seed=0):
    x, _, _ = sample_dough(DoughConfig(shape="cube", size=[0.04, 0.04], jitter=0.0), 0.005, np.random.default_rng(seed))
    return x


def _human_capture(T=3):
    """A 'human hand' (an icosphere mesh) sliding over a dough; the dough is pressed down 2 mm per frame."""
    rig = rig_from_observer(ring_cameras(4))
    cams = rig.pinhole_cameras()
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    V0, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    x = _dough()
    cap = Capture(rig=rig, embodiment="human", task="plasticine", hand_faces=F)
    rng = np.random.default_rng(1)
    doughs = []
    for t in range(T):
        xt = x.copy()
        xt[:, 2] *= 1 - 0.05 * t
        doughs.append(xt)
        V = V0 + np.array([-0.06 + 0.005 * t, 0.0, 0.08])
        depths = [render_depth(c, xt, SimDepthConfig(surface_radius=RADIUS), rng, hand_mesh=(V, F)) for c in cams]
        cap.add(0.1 * t, depths, hand_vertices=V)
    return cap, doughs, V0


def test_human_capture_round_trips_through_the_episode_file(tmp_path):
    cap, doughs, V0 = _human_capture()
    ep = build_episode(cap, RecorderConfig(n_object_particles=200, n_hand_particles=100, store_depth=True))
    path = write_episode(episode_path(tmp_path, "human", "plasticine", 0), ep)
    validate_episode(path)
    back = read_episode(path)
    assert back.domain == "real" and back.has_correspondence is False and back.dt == pytest.approx(0.1)
    for name in ("hand_particles", "object_particles", "hand_qpos", "wrist_pose", "action_qpos", "action_wrist"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ep, name))  # a file round trip: bitwise
    np.testing.assert_array_equal(back.extra["depth"], np.stack([np.stack(f.depths) for f in cap.frames]))
    np.testing.assert_array_equal(back.extra_static["camera_extrinsics"], cap.rig.extrinsics)
    assert back.hand_qpos.shape == (3, 0) and back.meta.params["contact"] == "unknown"
    # the hand moved rigidly by +5 mm in x per frame: the displacement action says exactly that and
    # the wrist pose follows (Kabsch of exact translations: float32 storage of ~0.1 m values)
    np.testing.assert_allclose(back.hand_displacement, np.broadcast_to([0.005, 0, 0], back.hand_displacement.shape),
                               atol=2e-8 * 10)
    np.testing.assert_allclose(np.diff(back.wrist_pose[:, 0]), 0.005, atol=1e-7)
    # each frame's object is the pressed dough (not the hand, which hovers above it)
    for t, x in enumerate(doughs):
        truth = ball_union_surface(x, RADIUS, np.random.default_rng(t))
        assert chamfer(back.object_particles[t], truth) < 0.006


def test_robot_capture_uses_forward_kinematics_and_the_commands_sent(tmp_path):
    from crosshand.robots.registry import get_hand

    hand = get_hand("ability")
    rig = rig_from_observer(ring_cameras(4))
    cams = rig.pinhole_cameras()
    x = _dough()
    cap = Capture(rig=rig, embodiment="ability", task="plasticine")
    rng = np.random.default_rng(2)
    wrist = np.array([-0.1, 0.0, 0.12, 1.0, 0.0, 0.0, 0.0])
    for t in range(2):
        q = hand.rest_q + 0.1 * t * (hand.upper - hand.lower)
        depths = [render_depth(c, x, SimDepthConfig(surface_radius=RADIUS), rng) for c in cams]
        cap.add(0.05 * t, depths, qpos=q, qvel=np.zeros(6), wrist_pose=wrist, action_qpos=q + 0.01,
                action_wrist=wrist)
    ep = build_episode(cap, RecorderConfig(n_object_particles=100))
    back = read_episode(write_episode(tmp_path / "ability.h5", ep))
    import torch

    X = hand.kinematics("cpu", "float64").particles(torch.as_tensor(np.stack([f.qpos for f in cap.frames])),
                                                    torch.as_tensor(np.stack([wrist, wrist]))).numpy()
    np.testing.assert_array_equal(back.hand_particles, X.astype(np.float32))
    np.testing.assert_array_equal(back.action_qpos[0], (cap.frames[0].qpos + 0.01).astype(np.float32))
    assert back.meta.joint_names == hand.joint_names and "qvel" in back.extra


def test_bad_captures_are_refused():
    cap, _, _ = _human_capture(2)
    cap.frames[1].time = 0.0
    with pytest.raises(ConfigError, match="increase"):
        build_episode(cap, RecorderConfig())
    cap.frames[1].time = 0.1
    cap.frames[1].hand_vertices = None
    with pytest.raises(ConfigError, match="either hand_vertices"):
        build_episode(cap, RecorderConfig())
