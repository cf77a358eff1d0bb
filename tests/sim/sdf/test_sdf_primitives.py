"""Analytic SDF primitives (crosshand.sim.sdf.primitives) against closed forms written here in numpy."""

import numpy as np
import pytest

PRM = {  # kind name -> parameter vector (vec4)
    "plane": (0.0, 0.0, 0.0, 0.0),
    "box": (0.05, 0.03, 0.02, 0.0),
    "sphere": (0.04, 0.0, 0.0, 0.0),
    "capsule": (0.015, 0.03, 0.0, 0.0),
    "cylinder": (0.025, 0.035, 0.0, 0.0),
}


def ref_sdf(kind: str, p: np.ndarray) -> np.ndarray:
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    a = PRM[kind]
    if kind == "plane":
        return z
    if kind == "box":
        q = np.abs(p) - np.array(a[:3])
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
    if kind == "sphere":
        return np.linalg.norm(p, axis=1) - a[0]
    if kind == "capsule":
        zc = np.clip(z, -a[1], a[1])
        return np.sqrt(x ** 2 + y ** 2 + (z - zc) ** 2) - a[0]
    if kind == "cylinder":
        dr = np.hypot(x, y) - a[0]
        dz = np.abs(z) - a[1]
        return np.minimum(np.maximum(dr, dz), 0) + np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
    raise KeyError(kind)


@pytest.fixture(scope="module")
def evaluate(ti_backend):
    import taichi as ti

    from crosshand.sim.sdf import primitives as P

    kinds = [P.PLANE, P.BOX, P.SPHERE, P.CAPSULE, P.CYLINDER]
    n_max = 4096
    pts = ti.Vector.field(3, ti.f32, shape=n_max)
    prm = ti.Vector.field(4, ti.f32, shape=len(kinds))
    phi = ti.field(ti.f32, shape=(len(kinds), n_max))
    nrm = ti.Vector.field(3, ti.f32, shape=(len(kinds), n_max))

    @ti.kernel
    def run(n: ti.i32):
        for i in range(n):
            for k in ti.static(range(len(kinds))):
                f, g = P.sdf_analytic(kinds[k], pts[i], prm[k])
                phi[k, i] = f
                nrm[k, i] = g

    prm.from_numpy(np.array([PRM[P.SHAPE_NAMES[k]] for k in kinds], np.float32))

    def ev(kind: str, p: np.ndarray):
        buf = np.zeros((n_max, 3), np.float32)
        buf[: len(p)] = p
        pts.from_numpy(buf)
        run(len(p))
        k = [P.SHAPE_NAMES[c] for c in kinds].index(kind)
        return phi.to_numpy()[k, : len(p)], nrm.to_numpy()[k, : len(p)]

    return ev


def _points(n=3000, seed=0):
    return np.random.default_rng(seed).uniform(-0.08, 0.08, size=(n, 3))


@pytest.mark.parametrize("kind", list(PRM))
def test_values_match_closed_form(evaluate, kind):
    p = _points()
    phi, _ = evaluate(kind, p)
    np.testing.assert_allclose(phi, ref_sdf(kind, p), atol=2e-7)
    assert (phi < 0).any() and (phi > 0).any()  # the sample straddles the surface


@pytest.mark.parametrize("kind", list(PRM))
def test_gradient_is_unit_and_matches_finite_differences(evaluate, kind):
    p = _points(seed=1)
    h = 1e-5
    fd = np.stack([(ref_sdf(kind, p + h * e) - ref_sdf(kind, p - h * e)) / (2 * h) for e in np.eye(3)], 1)
    # keep points where the closed form is smooth (its FD gradient is a unit vector)
    smooth = np.abs(np.linalg.norm(fd, axis=1) - 1) < 1e-4
    assert smooth.mean() > 0.95
    _, n = evaluate(kind, p)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(n[smooth], fd[smooth], atol=2e-3)


def test_degenerate_points_give_a_unit_normal(evaluate):
    origin = np.zeros((1, 3))
    for kind in PRM:
        _, n = evaluate(kind, origin)
        assert np.isfinite(n).all() and abs(np.linalg.norm(n) - 1) < 1e-6, kind
