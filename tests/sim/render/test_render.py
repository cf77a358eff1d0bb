"""Renders: projection geometry, occlusion, colour maps, GIF frames, clear errors on bad input."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.sim.render import (CameraConfig, ColorBar, RenderInputError, StyleConfig, fit_camera, floor_grid, gif_frame_count,
                        id_colors, read_image, render_episode, render_frame, render_sequence, save_png, scalar_colors,
                        write_gif)

FLAT = StyleConfig(background=(1.0, 1.0, 1.0), point_radius_px=0, depth_shading=0.0, sphere_shading=0.0)
RED, BLUE = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)


def _colored_pixels(img: np.ndarray) -> list[tuple[int, int]]:
    return [tuple(p) for p in np.argwhere((img != 255).any(axis=2))]


@pytest.mark.parametrize("camera, point, pixel", [
    # side view from +x: image right = +y, image up = +z; f = 50 px at fov 90 deg on 100 px
    (CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=90, width=100, height=100),
     (0.0, 0.25, 0.25), (37, 62)),  # u = 50 + 50*0.25 = 62.5, v = 50 - 12.5 = 37.5
    # top-down view: image right = +y, image up = -x
    (CameraConfig(azimuth_deg=0, elevation_deg=90, distance=1.0, fov_deg=90, width=100, height=100),
     (-0.11, 0.21, 0.0), (44, 60)),  # u = 50 + 50*0.21 = 60.5, v = 50 - 50*0.11 = 44.5
    # orthographic, 0.5 m tall on 100 px = 200 px/m, target moved to (0, 0, 0.1)
    (CameraConfig(target=(0.0, 0.0, 0.1), azimuth_deg=0, elevation_deg=0, distance=2.0, ortho_height=0.5,
                  width=120, height=100), (0.3, 0.1025, 0.0475), (60, 80)),  # u = 60 + 20.5, v = 50 + 10.5
    # viewed from +y (azimuth 90): image right = -x
    (CameraConfig(azimuth_deg=90, elevation_deg=0, distance=1.0, fov_deg=90, width=100, height=100),
     (-0.101, 0.0, 0.0), (50, 55)),  # u = 50 + 50*0.101 = 55.05
])
def test_known_point_lands_on_expected_pixel(camera, point, pixel):
    img = render_frame([np.array([point])], [RED], camera, style=FLAT)
    assert img.shape == (camera.height, camera.width, 3) and img.dtype == np.uint8
    assert _colored_pixels(img) == [pixel]
    assert tuple(img[pixel]) == (255, 0, 0)


def test_perspective_shrinks_with_distance():
    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=90, width=101, height=101)
    uv, depth = cam.project(np.array([[0.0, 0.2, 0.0], [-1.0, 0.2, 0.0]]))
    assert np.allclose(depth, [1.0, 2.0])
    assert np.allclose(uv[:, 0] - 50.5, [10.1, 5.05])  # offset halves at twice the depth


def test_points_behind_camera_are_not_drawn():
    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, width=50, height=50)
    img = render_frame([np.array([[2.0, 0.0, 0.0]])], [RED], cam, style=FLAT)  # behind the eye at x=1
    assert _colored_pixels(img) == []


@pytest.mark.parametrize("near_first", [True, False])
def test_nearer_point_occludes_farther(near_first):
    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=60, width=64, height=64)
    near = np.array([[0.3, 0.0, 0.0]])  # on the optical axis, closer to the eye at x = 1
    far = np.array([[-0.3, 0.0, 0.0]])
    sets, colors = ([near, far], [RED, BLUE]) if near_first else ([far, near], [BLUE, RED])
    img = render_frame(sets, colors, cam, style=FLAT, radii=[3, 3])
    assert tuple(img[32, 32]) == (255, 0, 0)
    assert not (img == [0, 0, 255]).all(axis=2).any()  # equal discs: the far one is fully hidden


def test_far_big_disc_shows_around_near_small_disc():
    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=60, width=64, height=64)
    pts = np.array([[-0.3, 0.0, 0.0], [0.3, 0.0, 0.0]])  # far then near, one set
    img = render_frame([pts[:1], pts[1:]], [BLUE, RED], cam, style=FLAT, radii=[4, 1])
    assert tuple(img[32, 32]) == (255, 0, 0)
    assert tuple(img[32, 35]) == (0, 0, 255)  # 3 px from the centre: only the far disc reaches


def test_depth_shading_darkens_farther_points():
    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=60, width=64, height=64)
    pts = np.array([[0.3, -0.1, 0.0], [-0.3, 0.1, 0.0]])  # near on the left, far on the right
    style = StyleConfig(point_radius_px=0, depth_shading=0.5, sphere_shading=0.0)
    img = render_frame([pts], [(1.0, 1.0, 1.0)], cam, style=style)
    levels = sorted(int(img[p][0]) for p in map(tuple, np.argwhere((img != 255).any(axis=2))))
    assert len(levels) == 1 and abs(levels[0] - 128) <= 1  # far = 50% darker; the near one stays white


def test_scalar_colors_hit_colormap_extremes():
    import matplotlib

    vals = np.array([2.0, 3.0, 7.0])
    rgb, bar = scalar_colors(vals, cmap="plasma", label="strain")
    assert (bar.vmin, bar.vmax) == (2.0, 7.0)
    cmap = matplotlib.colormaps["plasma"]
    assert np.allclose(rgb[0], cmap(0.0)[:3], atol=1e-6) and np.allclose(rgb[2], cmap(1.0)[:3], atol=1e-6)
    assert np.allclose(rgb[1], cmap(0.2)[:3], atol=1e-6)

    cam = CameraConfig(azimuth_deg=0, elevation_deg=0, distance=1.0, fov_deg=90, width=100, height=100)
    pts = np.array([[0.0, -0.205, 0.0], [0.0, 0.0, 0.0], [0.0, 0.205, 0.0]])
    img = render_frame([pts], [rgb], cam, style=FLAT)
    lo = np.round(np.array(cmap(0.0)[:3]) * 255).astype(np.uint8)
    hi = np.round(np.array(cmap(1.0)[:3]) * 255).astype(np.uint8)
    assert (img[50, 39] == lo).all() and (img[50, 60] == hi).all()


def test_scalar_colors_clip_outside_given_range():
    rgb, _ = scalar_colors(np.array([-5.0, 0.0, 10.0]), cmap="viridis", vmin=0.0, vmax=1.0)
    assert np.allclose(rgb[0], rgb[1]) and not np.allclose(rgb[1], rgb[2])


def test_colorbar_drawn_with_vmax_on_top():
    import matplotlib

    cam = CameraConfig(width=200, height=150)
    bar = ColorBar("viridis", 0.0, 1.0, "plastic strain")
    img = render_frame([np.zeros((0, 3))], [RED], cam, colorbar=bar)
    top = np.round(np.array(matplotlib.colormaps["viridis"](1.0)[:3]) * 255)
    bottom = np.round(np.array(matplotlib.colormaps["viridis"](0.0)[:3]) * 255)
    rows_top = np.argwhere((np.abs(img.astype(int) - top) <= 1).all(axis=2))[:, 0]
    rows_bot = np.argwhere((np.abs(img.astype(int) - bottom) <= 1).all(axis=2))[:, 0]
    assert len(rows_top) and len(rows_bot) and rows_top.max() < rows_bot.min()


def test_id_colors_distinct_per_material():
    rgb = id_colors(np.array([0, 1, 2, 0]))
    assert np.allclose(rgb[0], rgb[3]) and not np.allclose(rgb[0], rgb[1]) and not np.allclose(rgb[1], rgb[2])
    with pytest.raises(RenderInputError, match="integer"):
        id_colors(np.array([0.5]))


def test_nan_points_are_a_clear_error():
    pts = np.zeros((5, 3))
    pts[3, 1] = np.nan
    with pytest.raises(RenderInputError, match=r"point set 1: 1 points are NaN/inf \(first at index 3"):
        render_frame([np.zeros((2, 3)), pts], [RED, BLUE], CameraConfig(width=32, height=32))


def test_color_length_mismatch_is_a_clear_error():
    with pytest.raises(RenderInputError, match="colours of point set 0: 3 colours for 4 points"):
        render_frame([np.zeros((4, 3))], [np.zeros((3, 3))], CameraConfig(width=32, height=32))
    with pytest.raises(RenderInputError, match="2 point sets but 1 colour specs"):
        render_frame([np.zeros((4, 3)), np.zeros((1, 3))], [RED], CameraConfig(width=32, height=32))
    with pytest.raises(RenderInputError, match=r"expected an array \[N, 3\]"):
        render_frame([np.zeros((4, 2))], [RED], CameraConfig(width=32, height=32))


def test_png_round_trip(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    path = save_png(tmp_path / "a.png", img)
    assert np.array_equal(read_image(path), img)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]  # no temp file left behind


def test_gif_has_one_frame_per_input_even_when_frames_repeat(tmp_path):
    from PIL import Image, ImageSequence

    rng = np.random.default_rng(1)
    palette = rng.integers(0, 256, (6, 3), dtype=np.uint8)
    frames = [palette[rng.integers(0, 6, (16, 24))] for _ in range(4)]
    frames += [frames[-1]] * 3  # a scene at rest: identical frames
    path = write_gif(frames, tmp_path / "a.gif", fps=20)
    assert gif_frame_count(path) == 7
    with Image.open(path) as im:
        decoded = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
        assert im.info["duration"] == 50
    for got, want in zip(decoded, frames):  # <= 255 colours: exact (the toggled twin pixel too)
        assert np.array_equal(got, want)


def test_render_sequence_writes_pngs_and_gif(tmp_path):
    T = 3
    obj = np.zeros((T, 50, 3)) + np.linspace(0, 0.1, T)[:, None, None] * np.array([0, 1, 0])
    obj[:, :, 2] += np.linspace(0, 0.05, 50)[None, :]
    strain = np.abs(np.random.default_rng(2).normal(size=(T, 50)))
    rgb = np.stack([scalar_colors(s, vmin=0, vmax=3)[0] for s in strain])  # per-frame colours [T, N, 3]
    cam = CameraConfig(distance=0.6, width=80, height=60)
    frames = render_sequence([obj, floor_grid(0.2, 0.05)], [rgb, "0.8"], cam, png_dir=tmp_path / "png",
                             gif_path=tmp_path / "anim.gif", titles=[f"t={t}" for t in range(T)])
    assert len(frames) == T and not np.array_equal(frames[0], frames[-1])
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == [f"frame_{t:04d}.png" for t in range(T)]
    assert np.array_equal(read_image(tmp_path / "png" / "frame_0002.png"), frames[2])
    assert gif_frame_count(tmp_path / "anim.gif") == T
    with pytest.raises(RenderInputError, match="different frame counts"):
        render_sequence([obj, obj[:2]], [RED, RED], cam)


def test_parallel_sequence_equals_serial():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(4, 300, 3)) * 0.05
    colors = id_colors(rng.integers(0, 3, 300))
    cam = CameraConfig(distance=0.5, width=48, height=40)
    serial = render_sequence([pts], [colors], cam)
    parallel = render_sequence([pts], [colors], cam, workers=2)
    assert len(parallel) == 4 and not np.array_equal(serial[0], serial[1])
    assert all(np.array_equal(a, b) for a, b in zip(serial, parallel))


@pytest.mark.parametrize("ortho", [False, True])
def test_fit_camera_frames_every_point(ortho):
    rng = np.random.default_rng(4)
    pts = rng.uniform([0.2, -0.1, 0.0], [0.5, 0.3, 0.15], size=(500, 3))
    base = CameraConfig(azimuth_deg=30, elevation_deg=40, width=160, height=90,
                        ortho_height=1.0 if ortho else None)
    cam = fit_camera([pts], base)
    uv, depth = cam.project(pts)
    assert (depth > 0).all()
    assert (uv[:, 0] >= 0).all() and (uv[:, 0] < 160).all() and (uv[:, 1] >= 0).all() and (uv[:, 1] < 90).all()
    centre_uv, _ = cam.project(np.array([0.5 * (pts.min(0) + pts.max(0))]))
    assert np.allclose(centre_uv[0], [80, 45], atol=1e-6)
    assert (cam.azimuth_deg, cam.elevation_deg) == (30, 40)


def test_render_episode_file_to_gif(tmp_path):
    from crosshand.core.io import synthetic_episode, write_episode

    ep = synthetic_episode(T=4)
    path = write_episode(tmp_path / "toyhand-push-000000.h5", ep)
    frames = render_episode(path, gif_path=tmp_path / "ep.gif", camera=fit_camera(
        [ep.hand_particles, ep.object_particles], CameraConfig(width=96, height=72)))
    assert len(frames) == 4 and gif_frame_count(tmp_path / "ep.gif") == 4
    assert all((f != 255).any(axis=2).mean() > 0.05 for f in frames)  # particles drawn
