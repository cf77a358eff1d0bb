"""Targets: letters from strokes, point-cloud files, box poses."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.plan.targets import (LETTER_STROKES, BoxTarget, letter_target, load_point_cloud, stroke_distance)


@pytest.mark.parametrize("letter", sorted(LETTER_STROKES))
def test_pressed_letter_has_its_strokes_carved_out_of_the_top(letter):
    size, height, depth, width = 0.05, 0.02, 0.008, 0.2
    t = letter_target(letter, size, height, depth, width, center=(0.01, -0.02), n_points=400)
    p = t.points
    assert p.shape == (400, 3)
    assert np.all(np.abs(p[:, 0] - 0.01) <= size / 2) and np.all(np.abs(p[:, 1] + 0.02) <= size / 2)
    assert p[:, 2].min() >= 0 and p[:, 2].max() <= height
    # letter coordinates of every point: no point of the top layer lies on a stroke
    lx, ly = 0.5 - (p[:, 1] + 0.02) / size, (p[:, 0] - 0.01) / size + 0.5
    on = stroke_distance(letter, np.stack([lx, ly], 1)) <= width / 2
    assert not np.any(on & (p[:, 2] > height - depth))
    assert np.any(on) and np.any(~on & (p[:, 2] > height - depth))  # grooves have a floor, the rest a top
    raised = letter_target(letter, size, height, depth, width, n_points=300, mode="raised").points
    lx, ly = 0.5 - raised[:, 1] / size, raised[:, 0] / size + 0.5
    assert np.all(stroke_distance(letter, np.stack([lx, ly], 1)) <= width / 2 + 1e-12)


def test_raised_letters_differ_beyond_resampling():
    # 300 FPS points of a 5 cm letter sit ~4 mm apart: a resampled X is ~4.4 mm (Chamfer) from
    # itself, R/T/A 6-9 mm from it. (Pressed 8 mm grooves in 300 volume points are within that
    # sampling noise: 5.3 vs 5.4-5.7 mm.)
    from crosshand.plan.costs import chamfer_np

    pts = {k: letter_target(k, n_points=300, mode="raised").points for k in LETTER_STROKES}
    same = chamfer_np(pts["X"], letter_target("X", n_points=300, seed=5, mode="raised").points)
    assert all(chamfer_np(pts["X"], pts[k]) > 1.3 * same for k in "RTA")


def test_distance_to_a_stroke_in_closed_form():
    # T's stem is x = 0.5 from y = 0 to 1: a point at (0.8, 0.5) is 0.3 from it and 0.5 from the bar
    assert stroke_distance("T", np.array([[0.8, 0.5]]))[0] == pytest.approx(0.3)
    with pytest.raises(ConfigError, match="known letters"):
        stroke_distance("Q", np.zeros((1, 2)))


def test_point_cloud_files(tmp_path):
    import trimesh

    pts = np.random.default_rng(0).uniform(-0.02, 0.02, (500, 3))
    np.save(tmp_path / "t.npy", pts)
    np.testing.assert_array_equal(load_point_cloud(tmp_path / "t.npy").points, pts)
    assert load_point_cloud(tmp_path / "t.npy", n_points=100).points.shape == (100, 3)
    trimesh.PointCloud(pts).export(tmp_path / "t.ply")
    np.testing.assert_allclose(load_point_cloud(tmp_path / "t.ply").points, pts, atol=1e-7)  # PLY stores float32
    trimesh.creation.box(extents=[0.04, 0.04, 0.02]).export(tmp_path / "box.ply")
    surf = load_point_cloud(tmp_path / "box.ply", n_points=200).points
    assert surf.shape == (200, 3) and np.abs(surf).max(0) == pytest.approx([0.02, 0.02, 0.01], abs=1e-6)
    np.save(tmp_path / "bad.npy", np.zeros((5, 2)))
    for bad, msg in (("bad.npy", "finite \\[M, 3\\]"), ("missing.npy", "not found"), ("t.txt", ".npy or .ply")):
        if bad == "t.txt":
            (tmp_path / bad).write_text("1 2 3")
        with pytest.raises(SchemaError, match=msg):
            load_point_cloud(tmp_path / bad)


def test_box_target_points_and_centroid():
    ref = np.random.default_rng(1).uniform(-0.03, 0.03, (32, 3))
    t = BoxTarget([0.1, -0.05], 0.4, ref)
    P = t.points(z=0.03)
    np.testing.assert_allclose(P.mean(0)[:2], t.centroid_xy(), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(P[:, :2] - [0.1, -0.05], axis=1), np.linalg.norm(ref[:, :2], axis=1), atol=1e-15)
