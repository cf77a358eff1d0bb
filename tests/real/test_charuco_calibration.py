"""ChArUco calibration on synthetic rendered board images with known poses and intrinsics."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.core.frames import axis_angle_to_quat, quat_to_matrix
from crosshand.real.perception.charuco import (CharucoSpec, board_pose, calibrate_intrinsics, camera_extrinsics,
                                               render_board_view)

K = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1.0]])
SPEC = CharucoSpec()


def _pose(axis, angle, t):
    T = np.eye(4)
    a = np.asarray(axis, float)
    T[:3, :3] = quat_to_matrix(axis_angle_to_quat(a / np.linalg.norm(a), angle))
    T[:3, 3] = t
    return T


def _rotation_deg(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def test_board_pose_from_one_view():
    """Corners from a bilinearly warped image are good to ~0.2 px: at 600 px and 0.55 m that is
    ~0.2 mm laterally; over a 0.28 m board seen at a 23 deg tilt the pose is good to ~1 mm and
    ~0.3 deg (measured 0.8 mm, 0.26 deg); bounds 1.5 mm and 0.5 deg."""
    T_true = _pose([1, 0.3, 0], 0.4, [-0.14, -0.1, 0.55])
    img = render_board_view(SPEC, K, T_true, 640, 480)
    T = board_pose(img, SPEC, K)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 1.5e-3
    assert _rotation_deg(T[:3, :3], T_true[:3, :3]) < 0.5
    # the extrinsics follow: a board at a known world pose gives the camera's world pose
    T_world_board = _pose([1, 0, 0], np.pi, [0.1, 0.2, 0.0])
    T_world_cam = camera_extrinsics(T, T_world_board)
    expected = T_world_board @ np.linalg.inv(T_true)
    # the camera centre moves by the translation error plus the rotation error times its distance
    bound = 1.5e-3 + np.radians(0.5) * np.linalg.norm(T_true[:3, 3])
    assert np.linalg.norm(T_world_cam[:3, 3] - expected[:3, 3]) < bound


def test_intrinsics_from_several_views():
    """Five tilted views: fx, fy, cx, cy back within 1 % (a few px) of the truth."""
    rng = np.random.default_rng(0)
    images = []
    for k in range(6):
        axis = [rng.uniform(-1, 1), rng.uniform(-1, 1), 0.2]
        images.append(render_board_view(SPEC, K, _pose(axis, rng.uniform(0.3, 0.6),
                                                        [-0.14 + rng.uniform(-0.03, 0.03), -0.1, 0.6]), 640, 480))
    K_est, dist, rms = calibrate_intrinsics(images, SPEC, fix_distortion=True)
    assert rms < 0.5
    np.testing.assert_allclose(np.diag(K_est)[:2], [600, 600], rtol=0.01)
    np.testing.assert_allclose(K_est[:2, 2], [320, 240], atol=4.0)


def test_no_board_is_a_clear_error():
    with pytest.raises(ConfigError, match="corners found"):
        board_pose(np.full((480, 640), 255, np.uint8), SPEC, K)
    with pytest.raises(ConfigError, match="marker_length"):
        CharucoSpec(marker_length=0.05).board()
