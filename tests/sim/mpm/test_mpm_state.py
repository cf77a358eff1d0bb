"""MPMState: exact round-trips (solver and npz), shape validation, padding of batched scenes."""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box, sample_cylinder, sample_sphere
from crosshand.sim.mpm.state import MPMState


def _random_state(B=2, N=7, seed=0) -> MPMState:
    r = np.random.default_rng(seed)
    return MPMState(x=r.random((B, N, 3)), v=r.normal(size=(B, N, 3)), C=r.normal(size=(B, N, 3, 3)),
                    F=r.normal(size=(B, N, 3, 3)), Jp=r.random((B, N)), material=r.integers(0, 2, (B, N)),
                    vol=r.random((B, N)), active=r.random((B, N)) > 0.3, time=0.125, substep=17,
                    x0=r.random((B, N, 3)), particle_param=r.normal(size=(B, N)))


def _assert_equal(a: MPMState, b: MPMState) -> None:
    for name in ("x", "v", "C", "F", "Jp", "material", "vol", "active", "x0", "particle_param"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.time == b.time and a.substep == b.substep


def test_npz_round_trip_is_exact(tmp_path):
    s = _random_state()
    p = s.save(tmp_path / "s" / "state.npz")
    _assert_equal(MPMState.load(p), s)
    assert [q.name for q in p.parent.iterdir()] == ["state.npz"]  # atomic write leaves no temporary


def test_version_1_files_load_with_the_per_particle_defaults(tmp_path):
    """Files written before x0 / particle_param existed: x0 = x, particle_param = 0."""
    s = _random_state()
    old = {n: getattr(s, n) for n in ("x", "v", "C", "F", "Jp", "material", "vol", "active")}
    np.savez(tmp_path / "v1.npz", version=np.int64(1), time=np.float64(s.time), substep=np.int64(s.substep), **old)
    t = MPMState.load(tmp_path / "v1.npz")
    np.testing.assert_array_equal(t.x0, s.x.astype(np.float32))
    assert not t.particle_param.any() and t.substep == s.substep


def test_load_rejects_bad_files(tmp_path):
    with pytest.raises(SchemaError, match="not found"):
        MPMState.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(SchemaError, match="junk.npz"):
        MPMState.load(tmp_path / "junk.npz")
    s = _random_state()
    np.savez(tmp_path / "old.npz", version=0, x=s.x)
    with pytest.raises(SchemaError, match="version 0"):
        MPMState.load(tmp_path / "old.npz")


def test_shapes_are_validated():
    s = _random_state()
    with pytest.raises(SchemaError, match="Jp"):
        MPMState(x=s.x, v=s.v, C=s.C, F=s.F, Jp=s.Jp[:, :3], material=s.material, vol=s.vol, active=s.active)


def test_stack_pads_scenes_and_scene_extracts():
    a, b = _random_state(B=1, N=4, seed=1), _random_state(B=2, N=6, seed=2)
    s = MPMState.stack([a, b])
    assert (s.batch, s.n_particles) == (3, 6)
    assert not s.active[0, 4:].any() and np.array_equal(s.F[0, 5], np.eye(3))
    np.testing.assert_array_equal(s.scene(0).x[0, :4], a.x[0])
    np.testing.assert_array_equal(s.scene(2).x, b.x[1:2])


def test_sampling_volumes_and_assembly():
    x, vol = sample_box((0, 0, 0), (0.1, 0.2, 0.3), 0.01, jitter=0.5)
    assert len(x) == 10 * 20 * 30 and vol.sum() == pytest.approx(0.006)
    assert np.all(np.abs(x) <= np.array([0.05, 0.1, 0.15]) + 0.0025 + 1e-12)
    xs, vs = sample_sphere((0, 0, 0), 0.05, 0.005)
    assert np.all(np.linalg.norm(xs, axis=1) <= 0.05) and vs.sum() == pytest.approx(4 / 3 * np.pi * 0.05 ** 3)
    xc, vc = sample_cylinder((0, 0, 0), 0.05, 0.1, 0.005, axis="x")
    assert np.all(np.abs(xc[:, 0]) <= 0.05) and np.all(np.hypot(xc[:, 1], xc[:, 2]) <= 0.05)
    st = assemble_state([[ParticleSet(x[:5], vol[:5], "b", (1, 2, 3))], [ParticleSet(x[:3], vol[:3], "a")]],
                        ["a", "b"], {"a": 1.0, "b": 0.0})
    assert st.x.shape == (2, 5, 3) and st.counts().tolist() == [5, 3]
    assert st.material[0, 0] == 1 and st.Jp[0, 0] == 0.0 and st.Jp[1, 0] == 1.0
    np.testing.assert_array_equal(st.x0, st.x)  # the per-particle rest position
    with pytest.raises(ConfigError, match="rest value of Jp for material 'a'"):
        assemble_state([[ParticleSet(x[:3], vol[:3], "a")]], ["a", "b"], {"b": 0.0})
    np.testing.assert_array_equal(st.v[0, 0], [1, 2, 3])
