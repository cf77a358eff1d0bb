"""The Taichi sampler of baked SDF grids (crosshand.sim.sdf.volumes) against its numpy twin, on grids filled
with analytic distances (no mesh bake, so it runs wherever Taichi does: CROSSHAND_TEST_ARCH=cuda on
a GPU). The CUDA case matters: a rounding of the inside/outside-the-box test there once left every
interior point with phi >= 0 (colliders without an inside) while the CPU was exact."""
import numpy as np
import pytest

from crosshand.sim.sdf.mesh_bake import BakedSDF

from support.sdf_shapes import HALF, R, box_sdf, sphere_sdf


def analytic_bake(sdf, half_box: np.ndarray, spacing: float, key: str) -> BakedSDF:
    """The node values a perfect bake of this shape would hold on a box of half size half_box."""
    n = np.ceil(2 * half_box / spacing).astype(int) + 1
    origin = -spacing * (n - 1) / 2.0
    axes = [origin[k] + spacing * np.arange(n[k]) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return BakedSDF(sdf(grid).reshape(tuple(n)).astype(np.float32), origin, spacing, key)


@pytest.fixture(scope="module")
def box_bake():
    return analytic_bake(box_sdf, HALF + 0.012, 0.004, "box")  # pad 12 mm >= 3 spacings


@pytest.fixture(scope="module")
def sphere_bake():
    return analytic_bake(sphere_sdf, np.full(3, R + 0.009), 0.003, "sphere")


@pytest.fixture(scope="module")
def sampler(ti_backend, box_bake, sphere_bake):
    import taichi as ti

    from crosshand.sim.sdf.volumes import SDFVolumes

    vols = SDFVolumes([box_bake, sphere_bake, box_bake])
    assert len(vols.keys) == 2  # the repeated bake is stored once
    n_max = 6000
    pts = ti.Vector.field(3, ti.f32, shape=n_max)
    phi = ti.field(ti.f32, shape=n_max)
    nrm = ti.Vector.field(3, ti.f32, shape=n_max)

    @ti.kernel
    def run(vid: ti.i32, n: ti.i32):
        for i in range(n):
            f, g = vols.sample(vid, pts[i])
            phi[i] = f
            nrm[i] = g

    def ev(bake, p):
        buf = np.zeros((n_max, 3), np.float32)
        buf[: len(p)] = p
        pts.from_numpy(buf)
        run(vols.index(bake.key), len(p))
        return phi.to_numpy()[: len(p)], nrm.to_numpy()[: len(p)]

    return ev


def test_inside_points_are_negative_as_in_the_grid(sampler, box_bake, sphere_bake):
    for b, sdf in ((box_bake, box_sdf), (sphere_bake, sphere_sdf)):
        p = np.random.default_rng(1).uniform(b.origin, b.upper, size=(4000, 3))
        deep = sdf(p) < -0.004
        assert deep.sum() > 100
        phi, _ = sampler(b, p[deep])
        assert np.all(phi < -0.003), f"{b.key}: {np.sum(phi >= -0.003)} of {deep.sum()} interior points not inside"


def test_taichi_sampler_matches_trilinear_and_its_gradient(sampler, sphere_bake):
    b = sphere_bake
    p = np.random.default_rng(2).uniform(b.origin, b.upper, size=(4000, 3))
    phi, n = sampler(b, p)
    np.testing.assert_allclose(phi, b.sample(p), atol=1e-6)
    h = 1e-5
    fd = np.stack([(b.sample(p + h * e) - b.sample(p - h * e)) / (2 * h) for e in np.eye(3)], 1)
    fd /= np.linalg.norm(fd, axis=1, keepdims=True)
    cos = np.sum(fd * n, axis=1)
    assert np.quantile(cos, 0.02) > 0.999  # the few misses sit on cell faces (kinks of trilinear)
    # near the surface the normal is the sphere's radial direction
    shell = np.abs(np.linalg.norm(p, axis=1) - R) < b.spacing
    radial = p[shell] / np.linalg.norm(p[shell], axis=1, keepdims=True)
    assert np.sum(n[shell] * radial, axis=1).min() > 0.97


def test_outside_the_baked_box_is_conservative_and_points_away(sampler, box_bake):
    b = box_bake
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.2, 0.2, size=(3000, 3))
    outside = np.any((p < b.origin) | (p > b.upper), axis=1)
    p = p[outside]
    phi, n = sampler(b, p)
    box_gap = np.linalg.norm(p - np.clip(p, b.origin, b.upper), axis=1)
    true = box_sdf(p)
    assert np.all(phi >= box_gap - 1e-6) and np.all(phi <= true + 1e-5)
    # continuous across the box boundary (a plain distance-to-box would drop from >= pad to ~0)
    face = rng.uniform(b.origin, b.upper, size=(200, 3))
    face[:, 0] = b.upper[0]
    inner, _ = sampler(b, face - [1e-4, 0, 0])
    outer, _ = sampler(b, face + [1e-4, 0, 0])
    assert np.all(inner >= 3 * b.spacing - 2e-4)
    np.testing.assert_allclose(outer, inner, atol=2.5e-4)
    assert np.all(np.sum(n * (p - np.clip(p, b.origin, b.upper)), axis=1) > 0)
