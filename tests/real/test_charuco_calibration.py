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


def test_a_whole_rig_from_one_view_of_a_board_on_the_table():
    """The simulated 4-camera ring (D435 intrinsics, 0.55 m, 40 deg elevation) sees a 5 x 4 board of
    6 cm squares lying face up on the table (board z into the table: a half turn about world x),
    its first corner at (-0.15, 0.12, 0). Each camera's recovered centre lies within the pose
    bound of one view: corner noise ~0.2 px at f = 337 px and ~0.7 m is ~0.4 mm laterally, the
    board's tilt against the view (50 deg) makes the rotation good to ~0.5 deg, which moves the
    camera centre by 0.7 m * 0.5 deg = 6 mm (measured 0.9-3.5 mm, 0.13-0.27 deg); bound 1 cm (a sign
    or frame-order error is metres off)."""
    from crosshand.real.perception.charuco import calibrate_rig_extrinsics
    from crosshand.real.perception.rig import rig_from_observer
    from crosshand.sim.observe import ring_cameras

    spec = CharucoSpec(squares_x=5, squares_y=4, square_length=0.06, marker_length=0.045, dictionary="DICT_4X4_50")
    truth = rig_from_observer(ring_cameras(4))
    T_world_board = _pose([1, 0, 0], np.pi, [-0.15, 0.12, 0.0])
    images = {}
    for cam in truth.cameras:
        T_cam_board = np.linalg.inv(cam.T_array) @ T_world_board
        images[cam.name] = render_board_view(spec, cam.K_array, T_cam_board, cam.width, cam.height)
    start = rig_from_observer(ring_cameras(4, distance=0.6, azimuth0_deg=40.0))  # a rough first guess
    rig = calibrate_rig_extrinsics(start, images, spec, T_world_board)
    for got, want in zip(rig.cameras, truth.cameras):
        assert np.linalg.norm(got.T_array[:3, 3] - want.T_array[:3, 3]) < 0.01, got.name
        assert _rotation_deg(got.T_array[:3, :3], want.T_array[:3, :3]) < 1.0
    with pytest.raises(ConfigError, match="does not have"):
        calibrate_rig_extrinsics(start, {"cam9": images["cam0"]}, spec, T_world_board)
