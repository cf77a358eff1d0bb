"""Box pushing: the box moves when the hand pushes it and stays when it does not; its particles
ride rigidly on its pose; state round trips replay; B scenes equal B single-scene envs."""
from __future__ import annotations

import numpy as np
import pytest

from support.tolerance import rounding_atol

TINY = "configs/envs/push_tiny.yaml"


def make(overrides=()):
    from crosshand.sim.envs import load_env_config, make_env

    return make_env(load_env_config(TINY, list(overrides)))


@pytest.fixture(scope="module")
def env():
    e = make()
    yield e
    e.close()


def push(env, dx: float, dy: float = 0.0, n_fingers: int = 4, steps: int = 16):
    p = [{"dx": dx, "dy": dy, "n_fingers": float(n_fingers)}] * env.B
    return env.rollout(env.primitive_actions("Push", p, steps))


def test_box_moves_when_pushed(env):
    obs0 = env.reset(0)
    p0 = env.box_state().pose[0].copy()
    obs = push(env, dx=0.05)
    p1 = env.box_state().pose[0]
    assert p1[0] - p0[0] > 0.01, (p0, p1)
    assert any(o.contact.any() for o in obs)
    assert obs0.contact.sum() == 0


def test_box_stays_when_not_pushed(env):
    env.reset(0)
    p0 = env.box_state().pose[0].copy()
    obs = push(env, dx=-0.05)  # the hand moves away from the box
    p1 = env.box_state().pose[0]
    assert np.abs(p1[:3] - p0[:3]).max() < 1e-3 and np.abs(np.abs(p1[3:] @ p0[3:]) - 1) < 1e-6, (p0, p1)
    assert not any(o.contact.any() for o in obs)


def test_box_particles_ride_rigidly_on_the_box(env):
    from scipy.spatial.distance import pdist

    obs0 = env.reset(1)
    obs = push(env, dx=0.05)[-1]
    np.testing.assert_allclose(pdist(obs.object_particles[0]), pdist(obs0.object_particles[0]), atol=1e-5)
    T = env.box_pose_matrix()[0]
    np.testing.assert_allclose(obs.object_particles[0], env.box_points @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    size = np.asarray(env.config.box.size)
    on_face = np.isclose(np.abs(env.box_points), size / 2, atol=1e-6).any(axis=1)
    assert on_face.all() and len(env.box_points) == env.config.n_object_particles


def test_hand_particles_are_fk_of_the_measured_joints(env):
    import torch

    env.reset(0)
    obs = push(env, dx=0.03, steps=4)[-1]
    fk = env.hand.kinematics("cpu").particles(torch.as_tensor(obs.qpos), torch.as_tensor(obs.wrist_pose)).numpy()
    np.testing.assert_allclose(obs.hand_particles, fk, atol=1e-6)


def test_get_state_set_state_replays(env, tmp_path):
    from crosshand.sim.envs.base import EnvState

    env.reset(2)
    seq = env.primitive_actions("Push", [{"dx": 0.05, "dy": 0.01, "n_fingers": 2.0}], 12)
    for t in range(6):
        env.step(seq[t])
    saved = env.get_state()
    first = [env.step(seq[t]) for t in range(6, 12)]
    not_restored = [env.step(seq[t]) for t in range(6, 12)]  # what a set_state that did nothing gives
    env.set_state(EnvState.load(saved.save(tmp_path / "s.npz")))
    again = [env.step(seq[t]) for t in range(6, 12)]
    # Not a rounding comparison: PhysX keeps warm-start impulses and contact caches that no public
    # API saves, so a restored scene re-converges its iterative contact solve from another start and
    # agrees with the original to the solver's tolerance, not to float32 rounding (1.02e-4 m measured
    # on one machine). 1 mm is 1/60 of the 6 cm box; a restore that failed is off by centimetres.
    atol = 1e-3
    for a, b in zip(first, again):
        np.testing.assert_allclose(b.object_particles, a.object_particles, atol=atol)
        np.testing.assert_allclose(b.hand_particles, a.hand_particles, atol=atol)
    assert max(np.abs(n.hand_particles - a.hand_particles).max() for n, a in zip(not_restored, first)) > 10 * atol


def test_batched_env_equals_single_scene_envs():
    pushes = [{"dx": 0.05, "dy": 0.0, "n_fingers": 4.0}, {"dx": 0.03, "dy": 0.02, "n_fingers": 2.0}]
    both = make(["batch=2", "box.yaw_range=[-0.4, 0.4]"])
    both.reset(5)
    out2 = both.rollout(both.primitive_actions("Push", pushes, 10))
    for b in range(2):
        one = make(["box.yaw_range=[-0.4, 0.4]"])
        one.reset(5 + b)
        out1 = one.rollout(one.primitive_actions("Push", pushes[b:b + 1], 10))
        for o1, o2 in zip(out1, out2):
            # Each PhysX scene steps alone either way; what differs is the batched float32 host
            # algebra (pose -> particles, drive targets): ~100 chained roundings over 10 control
            # steps of values <= 0.1 m -> rounding_atol(float32, 0.1, 100) = 1.2e-6 m; 1e-5 leaves 8x.
            np.testing.assert_allclose(o2.scene(b).object_particles, o1.object_particles, atol=1e-5)
            np.testing.assert_allclose(o2.scene(b).hand_particles, o1.hand_particles, atol=1e-5)
        one.close()
    both.close()


def test_box_surface_points_cover_the_box(env):
    env.reset(3)
    pts = env.box_surface_points(0, 0.01)
    T = env.box_pose_matrix()[0]
    local = (pts - T[:3, 3]) @ T[:3, :3]
    half = np.asarray(env.config.box.size) / 2
    assert np.all(np.abs(local) <= half + 1e-6)
    assert np.all(np.isclose(np.abs(local), half, atol=1e-6).any(axis=1))  # every point on a face
    assert len(pts) >= 6 * 7 * 7 - 12 * 7 + 8  # 7 x 7 grid per 6 cm face, shared edges once
    np.testing.assert_allclose(env.box_pose()[0], env.box_state().pose[0])


@pytest.mark.parametrize("yaw", [0.0, 0.5])
def test_reset_aims_the_hands_front_at_the_box_face(yaw):
    """The front-most hand particle sits wrist_start x behind the box's -x face at the box's yaw
    (not behind its bounding circle), the front part (the fingers) centred on the box in y and
    low enough to hit it, and the hand starts in the Push primitive's start pose."""
    from crosshand.sim.envs.push import FRONT_DEPTH

    env = make([f"box.yaw_range=[{yaw}, {yaw}]"])
    obs = env.reset(0)
    H = obs.hand_particles[0].astype(np.float64)
    c = env.box_state().pose[0, :3]
    hx, hy, hz = np.asarray(env.config.box.size) / 2
    face = c[0] - (hx * abs(np.cos(yaw)) + hy * abs(np.sin(yaw)))
    np.testing.assert_allclose(H[:, 0].max(), face - env.config.wrist_start[0], atol=2e-4)
    front = H[H[:, 0] >= H[:, 0].max() - FRONT_DEPTH]
    assert abs((front[:, 1].min() + front[:, 1].max()) / 2 - c[1]) < 2e-4
    assert front[:, 2].min() < 2 * hz - 0.01  # the fingers reach the box, not over it
    np.testing.assert_allclose(obs.qpos[0], env.hand.primitives()["Push"].q0, atol=2e-3)
    env.close()


def test_push_start_pitch_tilts_the_reset_wrist_and_keeps_the_aim(env):
    """A Push spec's start_pitch (Shadow's, for its forearm) tilts the reset wrist about its own y
    axis, fingers down, and the front part is still aimed wrist_start x before the box face."""
    from crosshand.core.frames import quat_multiply

    spec = env.hand.primitives()["Push"].spec
    old = spec.start_pitch
    try:
        spec.start_pitch = 0.3
        obs = env.reset(0)
    finally:
        spec.start_pitch = old
    q = np.asarray(env.config.wrist_start[3:], float)
    want = quat_multiply(q / np.linalg.norm(q), np.array([np.cos(0.15), 0.0, np.sin(0.15), 0.0]))
    got = obs.wrist_pose[0, 3:].astype(np.float64)
    assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-5, (got, want)
    H = obs.hand_particles[0].astype(np.float64)
    face = env.box_state().pose[0, 0] - env.config.box.size[0] / 2
    np.testing.assert_allclose(H[:, 0].max(), face - env.config.wrist_start[0], atol=2e-4)


def test_env_parameters_per_scene_for_priors_and_state():
    """The env's own parameters (not the solver's) per scene: read back, routed by the generator's
    set_scene_params, saved in the state and restored; bad names and values are refused."""
    from crosshand.core.errors import ConfigError
    from crosshand.sim.generate.envs import scene_params, set_scene_params

    env = make(["batch=2"])
    try:
        env.reset(0)
        p = env.env_params()
        assert set(p) == {"env.table_friction", "env.box.mass", "env.box.friction"}
        np.testing.assert_allclose(p["env.box.mass"], [0.1, 0.1], rtol=1e-6)  # the preset's box (float32 in PhysX)
        set_scene_params(env, {"env.box.mass": np.array([0.05, 0.4]), "env.box.friction": np.array([0.2, 1.1])})
        got = scene_params(env)
        np.testing.assert_allclose(got["env.box.mass"], [0.05, 0.4], rtol=1e-6)
        np.testing.assert_allclose(got["env.box.friction"], [0.2, 1.1], rtol=1e-6)
        # a uniform box: I_zz = m (a^2 + b^2) / 12
        assert env.boxes[1].inertia[2] == pytest.approx(0.4 * (0.06 ** 2 * 2) / 12, rel=1e-5)
        st = env.get_state()
        env.set_env_param("env.box.mass", 1.0)
        env.set_state(st)
        np.testing.assert_allclose(env.env_params()["env.box.mass"], [0.05, 0.4], rtol=1e-6)
        with pytest.raises(ConfigError, match="env.box.mass"):
            env.set_env_param("env.box.mas", 1.0)
        with pytest.raises(ConfigError, match="> 0"):
            env.set_env_param("env.box.mass", [0.1, -1.0])
        with pytest.raises(ConfigError, match="not parameters of the push env"):
            set_scene_params(env, {"env.nothing": np.ones(2)})
    finally:
        env.close()


def test_action_hooks_and_targets_are_public(env):
    """A wrapper reads the drive targets and rewrites actions through public hooks: here one that
    holds the wrist, so a push leaves the wrist target where it was."""
    from crosshand.sim.envs.base import Action

    env.reset(0)
    q0, w0 = env.targets()
    st = env.get_state()
    np.testing.assert_array_equal(q0, st.target_qpos)
    np.testing.assert_array_equal(w0, st.target_wrist)
    seq = env.primitive_actions("Push", [{"dx": 0.05, "dy": 0.0, "n_fingers": 4.0}], 4)
    def hold_wrist(e, a):
        return Action(a.qpos, e.targets()[1])

    env.add_action_hook(hold_wrist)
    try:
        for t in range(len(seq)):
            env.step(seq[t])
        # the held target went through one float32 action (Action.checked): 8 roundings of values <= 1
        np.testing.assert_allclose(env.targets()[1], w0, atol=rounding_atol(np.float32, 1.0, 8))
    finally:
        env.remove_action_hook(hold_wrist)
    env.set_targets(q0, w0 + np.array([0.0, 0.0, 0.01, 0, 0, 0, 0]))
    assert env.targets()[1][0, 2] == pytest.approx(w0[0, 2] + 0.01, abs=1e-6)
