"""Measurement effects on the measured points: the rig's extrinsic offset and a depth bias.

Closed forms on a box seen by two cameras (one above, one beside it): which camera faces a point
decides the ray a depth bias moves it along; the off values leave the points untouched; the shape
filled into a corrected cloud moves with the correction."""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.diagnose.measured import Measurement
from crosshand.diagnose.fill import fill_cloud
from crosshand.diagnose.replay import correction_key, corrected_points, view_rays
from support.box_surface import lattice_and_visible_faces


def _box_cloud(half=0.02, top=0.02, n=15):
    u = np.linspace(-half * 0.9, half * 0.9, n)
    U, V = np.meshgrid(u, u)
    top_face = np.column_stack([U.ravel(), V.ravel(), np.full(U.size, top)])
    w = np.linspace(0.002, top * 0.9, n)
    U, W = np.meshgrid(u, w)
    side = np.column_stack([np.full(U.size, half), U.ravel(), W.ravel()])     # the +x face
    return np.concatenate([top_face, side]), len(top_face)


def _measurement(points, eyes):
    T = 1
    return Measurement("box", 0.02, points[None], np.ones((T, len(points)), bool), np.zeros((T, 4, 3)),
                       np.zeros(4, int), ["l"], False, {}, np.asarray(eyes, float))


EYES = [[0.0, 0.0, 0.3], [0.3, 0.0, 0.01]]   # above; beside the +x face


def test_view_rays_follow_the_camera_each_face_looks_at():
    pts, n_top = _box_cloud()
    m = _measurement(pts, EYES)
    rays = view_rays(m, 0)
    centre_top = np.argmin(np.linalg.norm(pts[:n_top, :2], axis=1))
    centre_side = n_top + np.argmin(np.linalg.norm(pts[n_top:, 1:] - [0.0, 0.01], axis=1))
    # the top faces only the camera above (towards the side camera: cos < 0.15), the side only the
    # side camera: each ray is the unit vector from that camera to the point
    up = pts[centre_top] - EYES[0]
    side = pts[centre_side] - EYES[1]
    assert np.allclose(rays[centre_top], up / np.linalg.norm(up), atol=1e-12)
    assert np.allclose(rays[centre_side], side / np.linalg.norm(side), atol=1e-12)


def test_depth_bias_and_offset_are_taken_out_of_the_points():
    pts, n_top = _box_cloud()
    m = _measurement(pts, EYES)
    assert np.array_equal(corrected_points(m, 0, {"observe.depth_bias": 0.0,
                                                  "observe.extrinsic_offset": (0.0, 0.0, 0.0)}), pts)
    b = 0.002
    c = corrected_points(m, 0, {"observe.depth_bias": b})
    rays = view_rays(m, 0)
    # a depth read b too far moved the point b along its ray: the correction moves it back
    assert np.allclose(c, pts - b * rays, atol=1e-15)
    centre_top = np.argmin(np.linalg.norm(pts[:n_top, :2], axis=1))
    assert c[centre_top, 2] - pts[centre_top, 2] == pytest.approx(b, rel=1e-3)   # the top rises by b
    off = np.array([0.001, -0.002, 0.0005])
    assert np.allclose(corrected_points(m, 0, {"observe.extrinsic_offset": tuple(off)}), pts - off, atol=1e-15)
    assert correction_key({"observe.depth_bias": 0.0, "observe.time_offset": 0.01}) == ()
    assert correction_key({"observe.depth_bias": b}) != correction_key({"observe.depth_bias": 2 * b})


def test_depth_bias_needs_the_cameras():
    pts, _ = _box_cloud()
    with pytest.raises(ConfigError, match="no camera extrinsics"):
        corrected_points(_measurement(pts, np.zeros((0, 3))), 0, {"observe.depth_bias": 0.001})


def test_fill_of_a_shifted_cloud_moves_with_the_offset():
    s, off = 0.005, 0.0045
    truth, cloud = lattice_and_visible_faces(s, off)
    shift = np.array([0.003, -0.002, 0.0])
    m = _measurement(cloud + shift, EYES)   # the rig reports the cloud displaced by `shift`
    x = fill_cloud(corrected_points(m, 0, {"observe.extrinsic_offset": tuple(shift)}), s, 0.0, offset=off)
    key = lambda a: set(map(tuple, np.round(a / 1e-6).astype(int)))
    assert key(x) == key(truth)
