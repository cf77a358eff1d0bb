"""The point-cloud stages of object perception, each on a closed form."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.real.perception import cloud as C
from crosshand.real.perception import surface as S
from crosshand.sim.observe.camera import PinholeCamera


def _cam(width=64, height=48, f=60.0, z=0.5):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down (camera z = world -z)
    T[2, 3] = z
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    return PinholeCamera(K, T, width, height, 0.1, 3.0)


def test_depth_back_projection_lands_on_the_plane_it_images():
    cam = _cam()
    depth = np.full((48, 64), 0.4)  # a flat floor 0.4 m below a downward camera at z = 0.5
    depth[0, 0] = 0.0  # no return
    depth[0, 1] = np.nan
    pts = C.depth_to_points(depth, cam)
    assert len(pts) == 48 * 64 - 2
    # z = 0.5 - 0.4 exactly up to rounding of one multiply-add (values ~0.5 m)
    np.testing.assert_allclose(pts[:, 2], 0.1, atol=4 * np.finfo(float).eps)
    with pytest.raises(ConfigError, match="depth image is"):
        C.depth_to_points(depth[:-1], cam)


def test_ransac_finds_the_table_not_a_large_vertical_face():
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(-0.2, 0.2, (3000, 2)), 0.01 + rng.normal(0, 5e-4, 3000)])
    wall = np.column_stack([np.full(4000, 0.05), rng.uniform(-0.1, 0.1, 4000), rng.uniform(0.0, 0.2, 4000)])
    plane = C.fit_table_plane(np.concatenate([table, wall]), 0.002, rng)
    assert plane.normal[2] > 0.999 and abs(plane.offset + 0.01) < 5e-4  # n.x + d = 0 at z = 0.01
    keep = C.remove_table(np.concatenate([table, wall]), plane, 0.002)
    assert keep[:3000].mean() < 0.01
    assert np.mean(keep[3000:] == (wall[:, 2] > 0.012)) > 0.99  # the wall stays, except its foot in the band


def test_outliers_and_islands_are_removed():
    rng = np.random.default_rng(1)
    blob = rng.normal(0, 0.005, (2000, 3))
    stray = rng.uniform(0.05, 0.1, (20, 3))
    pts = np.concatenate([blob, stray])
    keep = C.statistical_outliers(pts, 16, 2.0)
    assert keep[:2000].mean() > 0.9 and not keep[2000:].any()
    island = rng.normal(0.1, 0.001, (10, 3))
    keep = C.main_clusters(np.concatenate([blob, island]), 0.01, 0.1, 30)
    assert keep[:2000].all() and not keep[2000:].any()


def test_normals_face_the_camera_that_saw_them():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = 0.03 * u
    eyes = 0.5 * u  # each point seen from outside along its radius
    n = C.estimate_normals(pts, eyes, 16)
    assert np.mean(np.einsum("ni,ni->n", n, u)) > 0.99


def test_grid_poisson_of_a_sphere_is_the_sphere():
    """Exact oriented samples of a sphere of radius R: the iso-surface lies at R within one cell h
    (Gaussian smoothing of one cell shrinks a sphere by ~h^2 / R, linear interpolation < h / 2)."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    R, h = 0.03, 0.002
    grid = S.poisson_grid(R * u, u, h)
    r = np.linalg.norm(grid.surface_samples(), axis=1)
    assert len(r) > 1000 and np.all(np.abs(r - R) < h)
    inner = np.linalg.norm(grid.interior_samples(), axis=1)
    assert inner.max() < R + h
    # the interior fills the ball: node count x h^3 is its volume within 10 %
    assert abs(len(inner) * h ** 3 / (4 / 3 * np.pi * R ** 3) - 1) < 0.1


def test_footprint_fills_the_outline_seen_from_above():
    # the rim of a 2 cm square (what cameras above see of a box's top edge)
    t = np.linspace(-0.01, 0.01, 200)
    rim = np.concatenate([np.column_stack([t, np.full_like(t, s), np.full_like(t, 0.02)]) for s in (-0.01, 0.01)] +
                         [np.column_stack([np.full_like(t, s), t, np.full_like(t, 0.02)]) for s in (-0.01, 0.01)])
    fp = S.table_footprint(rim, 0.0, 0.001)
    assert np.all(fp[:, 2] == 0.0)
    area = len(fp) * 0.001 ** 2
    assert abs(area - 0.02 ** 2) / 0.02 ** 2 < 0.25  # the square's area within the rim's one-cell fringe


def test_surface_sampling_is_uniform_by_area_and_fps_spreads():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [3, 0, 0], [0, 1, 0.0]])
    F = np.array([[0, 1, 2], [3, 4, 5]])  # areas 0.5 and 1.5
    face, bary = S.sample_faces(V, F, 40000, np.random.default_rng(4))
    share = np.mean(face == 1)
    assert abs(share - 0.75) < 4 * np.sqrt(0.75 * 0.25 / 40000)  # binomial, 4 sigma
    assert np.all(bary >= 0) and np.allclose(bary.sum(1), 1.0)
    pts = S.barycentric_points(V, F, face, bary)
    idx = S.farthest_points(pts, 10)
    assert len(set(idx.tolist())) == 10
    with pytest.raises(ConfigError, match="fewer than"):
        S.farthest_points(pts[:5], 10)


def test_chamfer_matches_the_learners_definition():
    torch = pytest.importorskip("torch")
    from crosshand.learn.losses import chamfer as chamfer_torch

    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(50, 3)), rng.normal(size=(70, 3))
    ref = float(chamfer_torch(torch.as_tensor(x)[None], torch.as_tensor(y)[None])[0])
    # two means of 50 and 70 distances (~1): rounding ~ 100 eps
    assert abs(C.chamfer(x, y) - ref) < 100 * np.finfo(float).eps * 10


def test_hand_pixels_are_cleared_per_pixel_and_the_table_beside_it_kept():
    """A downward camera over the table (z = 0) and a 'hand' (an icosphere of radius 2 cm) hovering
    at z = 0.1: the returns on the sphere are the hand's, the table around it is kept, and the
    table's pixels behind the sphere were never measured (the sphere hid them)."""
    import trimesh

    from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth
    from crosshand.sim.observe.noise import DepthNoise

    cam = _cam(width=80, height=60, f=80.0, z=0.5)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    V, F = np.asarray(sphere.vertices) + [0.0, 0.0, 0.1], np.asarray(sphere.faces)
    render = SimDepthConfig(noise=DepthNoise(sigma_a=0.0, sigma_b=0.0), depth_unit=0.0)
    depth = render_depth(cam, None, render, np.random.default_rng(0), hand_mesh=(V, F))
    fused = C.fuse_depth([depth], [cam], hand_mesh=(V, F), hand_tolerance=0.002)
    on_table = np.abs(fused.points[:, 2]) < 1e-6
    assert on_table.all()  # nothing of the sphere is left
    n_sphere = int(np.sum(np.abs(depth.ravel() - 0.5) > 1e-3))  # pixels that saw the sphere, not the table
    assert n_sphere > 20 and len(fused.points) == fused.returns[0] - n_sphere


def test_a_hand_beside_its_posed_mesh_is_cleared_by_the_dilation_and_the_table_beyond_it_kept():
    """The real hand 2 mm beside its posed mesh (joints read a frame off the image, a calibration
    error): the same downward camera (f = 400 px) over the sphere 'hand' at z = 0.1 (0.4 m away:
    2 cm radius = 20 px, 2 mm = 2 px). Per pixel alone a crescent of the sphere's returns is kept
    as if it were the scene; widened by 3 mm (r = ceil(400 * 3 mm / 0.38 m) = 4 px at the sphere's
    nearest point) none is, and the table is lost only inside the widened silhouette: at most the
    pixels within r + 1 of the moved mesh's disc (radius 20 + 5 px from its centre)."""
    import trimesh

    from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth
    from crosshand.sim.observe.noise import DepthNoise

    W, H, f = 160, 120, 400.0
    cam = _cam(width=W, height=H, f=f, z=0.5)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    V, F = np.asarray(sphere.vertices) + [0.0, 0.0, 0.1], np.asarray(sphere.faces)
    render = SimDepthConfig(noise=DepthNoise(sigma_a=0.0, sigma_b=0.0), depth_unit=0.0)
    depth = render_depth(cam, None, render, np.random.default_rng(0), hand_mesh=(V, F))
    posed = (V + [0.002, 0.0, 0.0], F)
    per_pixel = C.fuse_depth([depth], [cam], hand_mesh=posed, hand_tolerance=0.002)
    assert np.sum(np.abs(per_pixel.points[:, 2]) > 1e-6) > 10  # sphere returns taken for the scene
    widened = C.fuse_depth([depth], [cam], hand_mesh=posed, hand_tolerance=0.002, hand_dilation=0.003)
    assert np.all(np.abs(widened.points[:, 2]) < 1e-6)        # only table left
    # the table kept: every table pixel farther than 25 px from the moved sphere's image centre
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    centre = np.array([W / 2, H / 2]) + [f * 0.002 / 0.4, 0.0]  # world +x is image +u for this camera
    table = np.abs(depth - 0.5) < 1e-6
    far = table & (np.hypot(u - centre[0], v - centre[1]) > 25)
    assert len(widened.points) >= int(far.sum())
    # no dilation without a reason: hand_dilation = 0 is the per-pixel rule exactly
    again = C.fuse_depth([depth], [cam], hand_mesh=posed, hand_tolerance=0.002, hand_dilation=0.0)
    np.testing.assert_array_equal(again.points, per_pixel.points)
