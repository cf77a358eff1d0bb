"""The plasticine env's protocol: observations in the particle representation, fixed object
correspondences, state round trips that replay, primitives; configs and dough shapes."""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.backend import fast_compile

TINY = "configs/envs/plasticine_tiny.yaml"


@pytest.fixture(scope="module")
def env(ti_backend):
    from crosshand.sim.envs import load_env_config, make_env

    e = make_env(load_env_config(TINY))
    yield e
    e.close()


def _press_actions(env, n: int, depth: float):
    from crosshand.sim.envs.base import Action

    obs = env.observe()
    out = []
    for k in range(n):
        w = obs.wrist_pose.copy()
        w[:, 2] -= depth * (k + 1) / n
        out.append(Action(obs.qpos.copy(), w))
    return out


def test_hand_particles_are_fk_of_the_measured_joints(env):
    import torch

    from crosshand.robots.sapien_hand import SapienHand  # noqa: F401  (the articulation the env measures)

    obs = env.reset(1)
    for a in _press_actions(env, 2, 0.01):
        obs = env.step(a)
    kin = env.hand.kinematics("cpu")
    fk = kin.particles(torch.as_tensor(obs.qpos), torch.as_tensor(obs.wrist_pose)).numpy()
    np.testing.assert_allclose(obs.hand_particles, fk, atol=1e-6)
    # independently: the particles in their link frames moved by SAPIEN's own link poses
    parts = env.hand.particles()
    T = env.hands[0].link_poses()[parts.link_ids]  # [Ne, 4, 4]
    world = np.einsum("nij,nj->ni", T[:, :3, :3], parts.points) + T[:, :3, 3]
    np.testing.assert_allclose(obs.hand_particles[0], world, atol=2e-4)
    assert obs.hand_particles.shape == (1, env.spec.n_hand_particles, 3)
    assert env.spec.hand_link_ids.shape == (env.spec.n_hand_particles,)
    assert obs.contact.shape == (1, len(env.spec.link_names))


def test_object_particles_are_a_fixed_fps_subset(env):
    obs0 = env.reset(2)
    idx = env.get_state().object_points[0]
    x = env.solver.get_state().x[0]
    np.testing.assert_array_equal(obs0.object_particles[0], x[idx])
    assert len(np.unique(idx)) == env.config.n_object_particles
    for a in _press_actions(env, 2, 0.02):
        obs = env.step(a)
    np.testing.assert_array_equal(env.get_state().object_points[0], idx)       # same material points
    np.testing.assert_array_equal(obs.object_particles[0], env.solver.get_state().x[0][idx])
    # farthest point sampling spreads the subset: its closest pair is farther apart than a random subset's
    from scipy.spatial.distance import pdist

    act = env.solver.get_state().active_x(0)
    rand = np.random.default_rng(0).choice(len(act), len(idx), replace=False)
    assert pdist(x[idx]).min() > pdist(env.dough_particles(0)[rand]).min()


# Why not under fast compile: SAPIEN restores the joints exactly, but recomputes the link poses from
# them, up to 1.2e-7 m away from the poses its integration had reached. The fast-compiled run of this
# press passes close to a switch in SAPIEN's step: at the 17th replayed physics step a 3e-5 N
# difference of the lagged MPM reaction moves middle_q2, which the rest pose holds at its lower
# limit (a unilateral constraint in PhysX), by 2.4e-5 rad in that one step (a 1e-6 m
# nudge of the restored wrist gives the same jump, 1e-7 m does not). Replays from the restored state
# agree to 5e-7, and the kernels read nothing out of bounds (ti debug mode gives the same gap).
@pytest.mark.skipif(fast_compile(), reason="under CROSSHAND_TI_FAST_COMPILE this press passes a switch in SAPIEN's "
                    "step that its restored link poses (1.2e-7 m off) flip: continued and restored runs differ by "
                    "3.1e-5 rad; it runs with kernels compiled as in production (make test-all)")
def test_get_state_set_state_replays_the_same_steps(env, tmp_path):
    from crosshand.sim.envs.base import EnvState

    env.reset(3)
    acts = _press_actions(env, 6, 0.03)
    for a in acts[:3]:
        env.step(a)
    saved = env.get_state()
    path = saved.save(tmp_path / "state.npz")

    def replay() -> tuple[list, list]:
        obs, gaps = [], []
        for a in acts[3:]:
            obs.append(env.step(a))
            gaps.append((env.coupling.state.gap.copy(), np.linalg.norm(env.coupling.state.force, axis=-1)))
        return obs, gaps

    first, gap = replay()
    env.set_state(saved)
    again, _ = replay()
    env.set_state(EnvState.load(path))
    loaded, _ = replay()
    # Not a rounding bound: the restored PhysX scene re-converges its iterative joint solve from
    # another warm start (see test_envs_push), and the MPM's float32 atomics sum in another order
    # on CUDA (1.02e-5 m on one particle measured on an H100, test_mpm_physics), so positions agree
    # to POS (1.3e-7 m measured on the CPU); a wrong restore is off by far more (checked below).
    POS = 2e-5
    d_c, F_c = env.coupling.contact_distance, env.coupling.config.contact_force
    for a, b, c, (g, f) in zip(first, again, loaded, gap):
        for field in ("hand_particles", "object_particles", "qpos", "wrist_pose"):
            np.testing.assert_allclose(getattr(b, field), getattr(a, field), atol=POS, err_msg=field)
            np.testing.assert_allclose(getattr(c, field), getattr(a, field), atol=POS, err_msg=field)
        # contact is gap < d_c or force > F_c. The gap moves with the particles and links (2 POS);
        # the force is a sum of B-spline-weighted node momenta, whose weights change by at most
        # 3 POS / dx relative when the particles move by POS: the replays agree on every flag whose
        # gap and force are farther than that from the thresholds
        decided = (np.abs(g - d_c) > 2 * POS) & (np.abs(f - F_c) > 3 * POS / env.solver.dx * max(F_c, f.max()))
        np.testing.assert_array_equal(b.contact[decided], a.contact[decided])
        np.testing.assert_array_equal(c.contact[decided], a.contact[decided])
    assert first[-1].step == again[-1].step == 6
    not_restored, _ = replay()  # the same actions from where the replay ended, not from the saved state
    assert max(np.abs(n.hand_particles - a.hand_particles).max() for n, a in zip(not_restored, first)) > 10 * POS


def test_state_of_another_task_or_size_is_refused(env):
    from crosshand.core.errors import SchemaError

    env.reset(0)
    st = env.get_state()
    st.task = "push"
    with pytest.raises(SchemaError, match="push"):
        env.set_state(st)


def test_primitives_give_actions_inside_the_limits(env):
    env.reset(0)
    names = env.primitive_names()
    assert set(names) == {"FingersPinch", "PalmPress", "ThumbPinch"}
    rng = np.random.default_rng(0)
    for name in names:
        p = env.sample_primitive(name, rng)
        prim = env.hand.primitives()[name]
        vec = np.array([p[0][k] for k in prim.param_names])
        assert np.all(vec >= prim.low) and np.all(vec <= prim.high)
        seq = env.primitive_actions(name, p, 5)
        assert seq.qpos.shape == (5, 1, env.hand.dof) and seq.wrist.shape == (5, 1, 7)
        assert np.all(seq.qpos >= env.hand.lower - 1e-6) and np.all(seq.qpos <= env.hand.upper + 1e-6)
        np.testing.assert_allclose(seq.wrist[0, 0], env.get_state().target_wrist[0], atol=1e-6)  # starts where the hand is
    with pytest.raises(ConfigError, match="Push"):
        env.sample_primitive("Push", rng)


def test_step_checks_the_action(env):
    from crosshand.sim.envs.base import Action

    obs = env.reset(0)
    with pytest.raises(ConfigError, match="Action.qpos"):
        env.step(Action(np.zeros((1, 3)), obs.wrist_pose))
    bad = obs.wrist_pose.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        env.step(Action(obs.qpos, bad))


# ---- configs and dough shapes (no simulation) ----------------------------------------------------
def test_env_config_errors_name_the_key():
    from crosshand.sim.envs import load_env_config

    with pytest.raises(ConfigError, match="doughh"):
        load_env_config(TINY, ["doughh.size=[0.03, 0.04]"])
    with pytest.raises(ConfigError, match="physics_dt / mpm.dt"):
        load_env_config(TINY, ["mpm.dt=3e-4"])
    with pytest.raises(ConfigError, match="reserved"):
        load_env_config(TINY, ["effects.hand.type=damping"])
    with pytest.raises(ConfigError, match="dough.shape"):
        load_env_config(TINY, ["dough.shape=torus"])
    with pytest.raises(ConfigError, match="type"):
        load_env_config(None, ["hand=ability"])
    cfg = load_env_config(TINY, ["material.yield_stress=2000", "effects.damp.type=damping", "effects.damp.rate=3"])
    assert cfg.material.yield_stress == 2000 and cfg.effects["damp"].rate == 3


@pytest.mark.parametrize("preset", ["plasticine", "plasticine_tiny", "push", "push_tiny"])
def test_presets_decode(preset):
    from crosshand.sim.envs import load_env_config

    cfg = load_env_config(f"configs/envs/{preset}.yaml")
    assert cfg.task == preset.split("_")[0]


def test_dough_shapes_volumes_and_placement():
    from crosshand.sim.envs.config import DoughConfig
    from crosshand.sim.envs.dough import dough_capacity, sample_dough

    dx = 0.005
    for shape, volume in (("cube", lambda s, h: s * s * h), ("cylinder", lambda s, h: np.pi * s * s / 4 * h)):
        cfg = DoughConfig(shape=shape, size=[0.04, 0.04], height_ratio=[0.5, 0.5], jitter=0.0)
        x, vol, drawn = sample_dough(cfg, dx, np.random.default_rng(0))
        assert drawn == shape
        assert abs(vol.sum() / volume(0.04, 0.02) - 1) < 0.08, (shape, vol.sum(), volume(0.04, 0.02))
        assert x[:, 2].min() == pytest.approx(cfg.particle_spacing(dx) / 2)
        assert abs(x[:, :2].mean(0)).max() < 1e-3
    cfg = DoughConfig(shape="blob", size=[0.05, 0.05], blob_roughness=0.2)
    x, vol, _ = sample_dough(cfg, dx, np.random.default_rng(1))
    r = np.linalg.norm(x - x.mean(0), axis=1)
    assert r.max() < 0.025 * 1.2 + dx and len(x) <= dough_capacity(cfg, dx)
    a, _, _ = sample_dough(cfg, dx, np.random.default_rng(1))
    np.testing.assert_array_equal(a, x)  # deterministic per seed
    drawn = {sample_dough(DoughConfig(), dx, np.random.default_rng(s))[2] for s in range(12)}
    assert drawn == {"cube", "cylinder", "blob"}


def test_dough_particles_all_is_every_active_particle(env):
    env.reset(4)
    st = env.solver.get_state()
    allx = env.dough_particles_all()
    assert len(allx) == env.B
    np.testing.assert_array_equal(allx[0], st.active_x(0))


def test_simulation_error_names_the_scenes(env):
    from crosshand.core.errors import SimulationError
    from crosshand.sim.envs.base import Action

    obs = env.reset(0)
    st = env.get_state()
    st.mpm.x[0, np.flatnonzero(st.mpm.active[0])[0]] = np.nan
    env.set_state(st)
    with pytest.raises(SimulationError) as info:
        env.step(Action(obs.qpos, obs.wrist_pose))
    assert info.value.scenes == [0]
    env.reset(0)  # usable again


def _held_frame_motion(e, seed: int, frames: int = 3, touch_free: bool = True) -> list[float]:
    """Largest particle displacement in each of the first `frames` frames after reset, the hand
    held where the reset put it (a centimetre above the dough: no contact)."""
    from crosshand.sim.envs.base import Action

    obs = e.reset(seed)
    hold = Action(obs.qpos.copy(), obs.wrist_pose.copy())
    x = [e.dough_particles(0)]
    for _ in range(frames):
        touched = e.step(hold).contact.any()
        assert not (touch_free and touched)
        x.append(e.dough_particles(0))
    return [float(np.abs(b - a).max()) for a, b in zip(x, x[1:])]


@contextmanager
def dough_settings(env, **values):
    """Temporarily other dough settings on the module's env (read at every reset), so no second
    solver of the same model is compiled beside the module's."""
    old = {k: getattr(env.config.dough, k) for k in values}
    for k, v in values.items():
        setattr(env.config.dough, k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(env.config.dough, k, v)


def test_the_dough_starts_settled(env):
    """No settling drop in an episode: with the hand held still above the dough (no contact), the
    first three frames move no particle by more than dough.settle_drift (10 um: under 1% of the
    1.2 mm drop an unsettled dough makes, and 1/20 of the depth sensor's 0.2 mm noise floor). An
    unsettled dough (settle_max_time 0: the dough as cut) fails the same check."""
    criterion = env.config.dough.settle_drift
    moved = _held_frame_motion(env, 5)
    assert env.settle_report.settled.all()
    assert max(moved) < criterion, moved
    # the report's drift is what its own check measured (hand off), not more than the criterion
    assert 0 < env.settle_report.drift[0] < criterion
    # (its bouncing dough even pushes on the hand a centimetre above it, through the grid)
    with dough_settings(env, settle_max_time=0.0):
        assert _held_frame_motion(env, 5, touch_free=False)[0] > 100 * criterion


def test_a_blob_that_would_roll_rests_on_its_flat_bottom(env):
    """A lobed blob on its curved underside rolls while it settles (its centre of mass is not over
    its lowest point); cut flat at the bottom (dough.blob_flat) it rests where it was cut: its
    centre of mass moves by about the sag alone, and the first frames stay under the criterion.
    The blob is 5 cm wide (about 500 particles at the tiny preset's 5 mm spacing), seed 0."""
    from crosshand.sim.envs.dough import sample_dough
    from crosshand.sim.envs.plasticine import UnsettledDoughWarning

    def com_shift(seed: int) -> np.ndarray:
        cut, _, _ = sample_dough(env.config.dough, env.config.mpm.dx, np.random.default_rng(seed))
        moved = _held_frame_motion(env, seed)
        assert env.settle_report.settled.all() and max(moved) < env.config.dough.settle_drift, moved
        return env.dough_particles(0).mean(0) - cut.mean(0)

    with dough_settings(env, shape="blob", size=[0.05, 0.05], jitter=0.0):
        flat = com_shift(0)
        # the sag: about one spacing down (the lowest particles start half a spacing up, then the
        # floor layer and the elastic load); sideways far less than one spacing
        assert abs(flat[2]) < 2 * env.config.dough.particle_spacing(env.config.mpm.dx)
        assert np.linalg.norm(flat[:2]) < 1e-3, flat
        # the same blob uncut rolls while it settles (measured: 14.6 mm in 0.9 s, 13.3 mm in 0.3 s
        # against 0.2 mm cut flat); capped here at 0.3 s, where it is still rolling: a warning
        with dough_settings(env, blob_flat=0.0, settle_max_time=0.3, settle_unsettled="warn"):
            cut, _, _ = sample_dough(env.config.dough, env.config.mpm.dx, np.random.default_rng(0))
            with pytest.warns(UnsettledDoughWarning):
                env.reset(0)
            rolled = env.dough_particles(0).mean(0) - cut.mean(0)
        assert np.linalg.norm(rolled[:2]) > 5e-3, rolled


def test_a_dough_still_moving_at_the_cap_is_an_error_or_a_warning(env):
    """One frame of settling cannot pass a check of three frames: the default is an error naming
    the scene, its seed and the drift left (the generator records that episode as failed); with
    settle_unsettled: warn the reset goes on with the dough as it is, and the env stays usable."""
    from crosshand.core.errors import SimulationError
    from crosshand.sim.envs.base import Action
    from crosshand.sim.envs.plasticine import UnsettledDoughWarning

    with dough_settings(env, settle_max_time=env.config.dt):
        with pytest.raises(SimulationError, match=r"not settled .*scene 0 \(seed 7, cube\): [0-9.]+ um") as info:
            env.reset(7)
        assert info.value.scenes == [0]
        assert not env.settle_report.settled[0] and env.settle_report.drift[0] > env.config.dough.settle_drift
        assert env.settle_report.substeps == int(round(env.config.dt / env.config.mpm.dt))
        with dough_settings(env, settle_unsettled="warn"):
            with pytest.warns(UnsettledDoughWarning, match="seed 7"):
                obs = env.reset(7)
    obs = env.step(Action(obs.qpos, obs.wrist_pose))
    assert obs.step == 1
    env.reset(0)
    assert env.settle_report.settled.all()
