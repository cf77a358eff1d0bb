"""Virtual depth cameras (crosshand.sim.observe): visibility, occlusion, noise model, fusion, resampling."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.observe import (CameraPose, DepthCameraConfig, DepthNoise, DepthObserver, Intrinsics, ObserverConfig,
                         PinholeCamera, extrinsic_offset, render_spheres, resample, ring_cameras)

NO_NOISE = DepthNoise(sigma_a=0.0, sigma_b=0.0)


def down_camera(height: float = 0.5, width: int = 160, rows: int = 120, f: float = 200.0, x: float = 0.0,
                name: str = "down") -> DepthCameraConfig:
    """Looks straight down at the origin from `height`; image x along world +x."""
    return DepthCameraConfig(name=name, intrinsics=Intrinsics(width=width, height=rows, fx=f, fy=f),
                             pose=CameraPose(eye=[x, 0.0, height], target=[x, 0.0, 0.0], up=[0.0, 1.0, 0.0]))


def plane(half: float, spacing: float, z: float = 0.0) -> np.ndarray:
    g = np.arange(-half, half + 1e-12, spacing)
    X, Y = np.meshgrid(g, g)
    return np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=1)


def test_camera_conventions_round_trip():
    cam = PinholeCamera.from_config(DepthCameraConfig(pose=CameraPose(eye=[0.4, 0.2, 0.3], target=[0.0, 0.0, 0.02])))
    uv, z = cam.project(np.array([[0.0, 0.0, 0.02]]))
    assert np.allclose(uv[0], [320.0, 240.0], atol=1e-9)  # the target is on the optical axis
    assert z[0] == pytest.approx(np.linalg.norm([0.4, 0.2, 0.28]))
    pix = np.array([0, 641, 640 * 480 - 1])
    pts = cam.backproject(pix, np.array([0.3, 0.5, 0.9]))
    uv, z = cam.project(pts)
    # back-projection then projection: ~10 float64 roundings of pixel coordinates <= 640 (1.4e-12
    # px); 1e-6 px is loose on purpose: a convention error (half-pixel, row/column swap) is >= 0.5 px
    assert np.allclose(uv, np.stack([pix % 640 + 0.5, pix // 640 + 0.5], 1), atol=1e-6)
    assert np.allclose(z, [0.3, 0.5, 0.9])
    # image rows grow downwards: a point higher in the world projects to a smaller row
    (u_hi, v_hi), (u_lo, v_lo) = cam.project(np.array([[0.0, 0.0, 0.06], [0.0, 0.0, -0.02]]))[0]
    assert v_hi < v_lo


def test_sphere_depth_matches_brute_force_ray_casting():
    rng = np.random.default_rng(1)
    cam = PinholeCamera.from_config(down_camera())
    centers = rng.uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.03], size=(200, 3))
    r = 0.004
    hits = render_spheres(cam, centers, r)
    o, d = cam.pixel_rays_world(hits.pix)
    oc = centers[None] - o[:, None]  # [M, N, 3]
    a = np.einsum("mi,mni->mn", d, oc)
    h2 = (oc ** 2).sum(-1) - a ** 2
    s = np.where(h2 <= r * r, a - np.sqrt(np.maximum(r * r - h2, 0)), np.inf)
    s_min = s.min(1)
    dz = 1.0 / np.linalg.norm(cam.pixel_directions_cam(hits.pix), axis=1)
    # the two paths solve the ray-sphere root differently; a grazing ray's sqrt(r^2 - h^2) keeps only
    # half the float64 digits, sqrt(eps) r = 1.5e-8 * 4e-3 m = 6e-11 m: 1e-9 m covers that 16 times
    assert np.allclose(hits.depth, s_min * dz, atol=1e-9)
    assert np.array_equal(hits.index, s.argmin(1))
    # and no pixel outside the hit list is hit by any ball
    all_pix = np.arange(cam.width * cam.height)
    missed = np.setdiff1d(all_pix, hits.pix)[::7]
    o, d = cam.pixel_rays_world(missed)
    oc = centers[None] - o[:, None]
    a = np.einsum("mi,mni->mn", d, oc)
    assert np.all((oc ** 2).sum(-1) - a ** 2 > r * r - 1e-12)


def test_point_behind_another_is_not_observed():
    cam = PinholeCamera.from_config(down_camera())
    front = np.array([[0.0, 0.0, 0.05]])
    back = np.array([[0.0, 0.0, 0.0]])  # straight below, from the camera: behind the front ball
    hits = render_spheres(cam, np.concatenate([front, back]), np.array([0.01, 0.005]))
    assert len(hits.pix) > 20 and np.all(hits.index == 0)
    alone = render_spheres(cam, back, 0.005)  # the back ball is visible on its own
    assert len(alone.pix) > 5


def test_plane_points_lie_on_the_plane_within_the_noise_model():
    s, r = 0.002, 0.0015  # spacing, ball radius: the balls overlap and close the surface
    pts = plane(0.02, s)
    base = dict(cameras=[down_camera()], surface_radius=r, hand_occlusion="none", count=500, voxel=0.0,
                workspace_lo=[-1, -1, -1], workspace_hi=[1, 1, 1])
    clean = DepthObserver(ObserverConfig(noise=NO_NOISE, **base))
    f = clean.observe(pts, np.random.default_rng(0))
    interior = np.all(np.abs(f.points[:, :2]) < 0.02 - r, axis=1)  # the border balls show their sides
    z = f.points[interior, 2].astype(np.float64)
    # straight down, the surface is the balls' caps: between the dip at the centre of 4 balls and the top
    assert interior.sum() > 300 and z.max() <= r + 1e-6 and z.min() >= np.sqrt(r * r - s * s / 2) - 2e-5
    assert np.all(np.abs(f.points[:, :2]) <= 0.02 + r + 1e-6)
    # noise: a plane of densely overlapping balls is flat to 4e-5 m, so the residual is the sensor's
    dense = plane(0.02, 0.0005)
    noise = DepthNoise(sigma_a=3e-4, sigma_b=4e-3)
    noisy = DepthObserver(ObserverConfig(noise=noise, **{**base, "count": 3000, "cameras": [down_camera(f=1000.0)]}))
    f = noisy.observe(dense, np.random.default_rng(0))
    assert f.real.all()
    resid = f.points[:, 2].astype(np.float64) - r  # noise is axial = along z for this camera
    expect = noise.sigma(0.5 - r)
    assert np.std(resid) == pytest.approx(expect, rel=0.1)
    assert abs(np.mean(resid)) < 4 * expect / np.sqrt(len(resid)) + 1e-4
    # a tilted camera sees the same plane: points within a ball radius of it
    tilted = DepthCameraConfig(intrinsics=Intrinsics(width=160, height=120, fx=200, fy=200),
                               pose=CameraPose(eye=[0.35, 0.0, 0.35], target=[0.0, 0.0, 0.0]))
    f = DepthObserver(ObserverConfig(noise=NO_NOISE, **{**base, "cameras": [tilted]})).observe(pts, np.random.default_rng(0))
    assert f.n_measured > 100 and np.all(np.abs(f.points[:, 2]) <= r + 1e-6)


def test_depth_noise_statistics_and_outliers():
    rng = np.random.default_rng(0)
    noise = DepthNoise(sigma_a=1e-4, sigma_b=5e-3, bias=2e-3)
    for depth in (0.3, 1.0):  # sigma(z) = a + b z^2: 5.5e-4 m and 5.1e-3 m
        z = np.full(200_000, depth)
        out, kept = noise.apply(z, rng)
        assert kept.all()
        assert np.std(out - z) == pytest.approx(1e-4 + 5e-3 * depth ** 2, rel=0.01)
        assert np.mean(out - z) == pytest.approx(2e-3, abs=5 * noise.sigma(depth) / np.sqrt(len(z)))
    wild = DepthNoise(sigma_a=1e-5, sigma_b=0.0, outlier_fraction=0.1, outlier_range=0.05)
    out, _ = wild.apply(np.full(200_000, 0.5), rng)
    far = np.abs(out - 0.5) > 1e-4  # beyond 10 sigma: an outlier (a uniform one lands inside with p = 0.002)
    assert np.mean(far) == pytest.approx(0.1 * (1 - 1e-4 / 0.05), abs=0.003)
    assert np.abs(out - 0.5).max() <= 0.05
    out, kept = DepthNoise(dropout=0.25).apply(np.ones(100_000), rng)
    assert np.mean(~kept) == pytest.approx(0.25, abs=0.01)


def test_hand_mesh_occludes_object_points_behind_it():
    import trimesh

    pts = plane(0.03, 0.002)
    occluder = trimesh.creation.box(extents=[0.03, 0.08, 0.005])
    occluder.apply_translation([-0.02, 0.0, 0.1])  # covers x in [-0.035, -0.005], between camera and plane
    mesh = (np.asarray(occluder.vertices), np.asarray(occluder.faces))
    cfg = ObserverConfig(cameras=[down_camera()], surface_radius=0.0015, hand_occlusion="mesh", noise=NO_NOISE,
                         count=2000, voxel=0.0, workspace_lo=[-1, -1, -1], workspace_hi=[1, 1, 1])
    obs = DepthObserver(cfg)
    free = obs.observe(pts, np.random.default_rng(0))
    hidden = obs.observe(pts, np.random.default_rng(0), hand_mesh=mesh)
    # the shadow of the box on the plane (camera at 0.5 m, box at 0.1 m: scale 0.5 / 0.4)
    shadow = (hidden.points[:, 0] < -0.005 * 1.25 - 0.002) & (hidden.points[:, 0] > -0.035 * 1.25 + 0.002)
    assert not shadow[hidden.real].any()
    assert ((free.points[:, 0] < -0.01) & (free.points[:, 0] > -0.04)).sum() > 200
    assert hidden.n_measured < 0.8 * free.n_measured
    assert (hidden.points[:, 0] > 0.0).sum() > 500  # the unshadowed half is still seen
    # the same occluder as hand particles (balls) hides the same region
    cfg_p = ObserverConfig(**{**cfg.__dict__, "hand_occlusion": "particles", "hand_particle_radius": 0.003})
    gx, gy = np.meshgrid(np.arange(-0.035, -0.005 + 1e-9, 0.002), np.arange(-0.04, 0.04 + 1e-9, 0.002))
    occ_pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.1)], 1)  # the box's top face as particles
    hp = DepthObserver(cfg_p).observe(pts, np.random.default_rng(0), hand_points=np.asarray(occ_pts))
    core = (hp.points[:, 0] < -0.012) & (hp.points[:, 0] > -0.04)
    assert not core[hp.real].any()


def test_fixed_count_and_no_correspondences():
    rng = np.random.default_rng(0)
    g = np.linspace(-0.02, 0.02, 15)
    cube = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3) + [0.0, 0.0, 0.021]
    obs = DepthObserver(ObserverConfig(cameras=ring_cameras(3, intrinsics=Intrinsics(160, 120, 100, 100)),
                                       count=256, noise=DepthNoise(sigma_a=2e-4, sigma_b=0.0)))
    a, b = obs.observe(cube, rng), obs.observe(cube, rng)  # the same static object, two frames
    assert a.points.shape == b.points.shape == (256, 3) and a.points.dtype == np.float32
    assert a.real.all() and a.n_measured > 256
    # same surface (every point of b is near a point of a) ...
    d_ab = np.linalg.norm(b.points[:, None] - a.points[None], axis=-1).min(1)
    assert np.median(d_ab) < 0.006
    # ... but point i of one frame is not point i of the next
    assert np.median(np.linalg.norm(a.points - b.points, axis=1)) > 0.01
    # the top face is seen, the bottom face (on the table, looking from above) is not
    assert a.points[:, 2].max() > 0.04 and a.points[:, 2].min() > 0.0
    # fewer measured points than count: all of them, plus repeats marked not real
    few = np.arange(30, dtype=float)[:, None] * np.array([[1.0, 0.0, 0.0]])
    p, real = resample(few, 100, rng)
    assert p.shape == (100, 3) and real.sum() == 30
    assert np.array_equal(np.sort(p[real][:, 0]), np.arange(30.0))
    p, real = resample(np.zeros((0, 3)), 10, rng)
    assert p.shape == (10, 3) and not real.any()


def test_extrinsic_error_moves_that_cameras_points():
    pts = plane(0.02, 0.002)
    cfg = ObserverConfig(cameras=[down_camera()], surface_radius=0.0015, hand_occlusion="none", noise=NO_NOISE,
                         count=300, voxel=0.0, workspace_lo=[-1, -1, -1], workspace_hi=[1, 1, 1])
    obs = DepthObserver(cfg)
    ref = obs.observe(pts, np.random.default_rng(0))
    up = extrinsic_offset([0.0, 0.0, 0.004], [0.0, 0.0, 0.0])  # the real camera sits 4 mm higher than calibrated
    moved = obs.observe(pts, np.random.default_rng(0), camera_offsets=[up])
    assert np.median(moved.points[:, 2]) == pytest.approx(np.median(ref.points[:, 2]) - 0.004, abs=3e-4)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="hand_occlusion"):
        DepthObserver(ObserverConfig(hand_occlusion="meshes"))
    with pytest.raises(ConfigError, match=r"cameras\[0\].*pose"):
        DepthObserver(ObserverConfig(cameras=[DepthCameraConfig(pose=CameraPose(eye=[0, 0, 1]))]))
    with pytest.raises(ConfigError, match="noise.dropout"):
        DepthObserver(ObserverConfig(noise=DepthNoise(dropout=1.5)))
    with pytest.raises(ConfigError, match="names must be unique"):
        DepthObserver(ObserverConfig(cameras=[down_camera(), down_camera()]))
