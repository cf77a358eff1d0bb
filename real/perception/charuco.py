"""Camera calibration from a ChArUco board (OpenCV's cv2.aruco): intrinsics from several views,
and each camera's extrinsics from one view of a board lying at a known pose in the world.

    board = CharucoSpec(squares_x=7, squares_y=5, square_length=0.04, marker_length=0.03)
    K, dist, rms = calibrate_intrinsics(images, board)            # several views of the board
    T_cam_board = board_pose(image, board, K, dist)               # one view -> pose of the board
    T_world_cam = T_world_board @ inv(T_cam_board)                # camera_extrinsics(...)

Board frame (OpenCV's CharucoBoard): origin at the outer corner of the first square, x along the
squares_x direction, y along squares_y, z = x cross y (into the board seen from its printed side);
the chessboard corners lie at (i * square_length, j * square_length, 0), i, j >= 1. A board
printed and laid face up on the table with its y axis pointing to world -y has T_world_board =
a rotation of pi about world x (z into the table) placed at the board's first corner.

Pose accuracy from one view is set by the corner detection (subpixel, ~0.1 px): at 0.5 m and
f = 600 px that is ~0.1 mm per corner; the solvePnP pose over ~20 corners is a few tenths of a mm
and a few hundredths of a degree, well under the depth noise of the cameras.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from crosshand.core.errors import ConfigError

DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_100", "DICT_5X5_50", "DICT_5X5_100", "DICT_6X6_50", "DICT_6X6_250")


@dataclass
class CharucoSpec:
    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.04          # m
    marker_length: float = 0.03          # m (< square_length)
    dictionary: str = "DICT_5X5_100"

    def validate(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError(f"charuco: need at least 3 x 3 squares, got {self.squares_x} x {self.squares_y}")
        if not 0 < self.marker_length < self.square_length:
            raise ConfigError(f"charuco: need 0 < marker_length < square_length [m], got {self.marker_length}, "
                              f"{self.square_length}")
        if self.dictionary not in DICTIONARIES:
            raise ConfigError(f"charuco.dictionary {self.dictionary!r}: choose one of {', '.join(DICTIONARIES)}")

    def board(self):
        import cv2

        self.validate()
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length, d)

    def image(self, pixels_per_square: int = 100) -> np.ndarray:
        """The printable board as a grey image [H, W] uint8, no margin: pixel (u, v) covers board
        point ((u + 0.5) / pixels_per_square * square_length, (v + 0.5) / ... , 0)."""
        size = (self.squares_x * pixels_per_square, self.squares_y * pixels_per_square)
        return self.board().generateImage(size, marginSize=0, borderBits=1)


def opencv_K(K: np.ndarray) -> np.ndarray:
    """Our K (pixel centres at +0.5, crosshand.sim.observe.camera) -> OpenCV's (centres at integers)."""
    K = np.array(K, dtype=np.float64)
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    return K


def project_K(K_cv: np.ndarray) -> np.ndarray:
    """OpenCV's K -> ours (the inverse of opencv_K)."""
    K = np.array(K_cv, dtype=np.float64)
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return K


def detect_corners(image: np.ndarray, spec: CharucoSpec) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners of one grey (or BGR) image: (pixel coordinates [n, 2] in OpenCV's convention,
    pixel centres at integers; corner ids [n])."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    detector = cv2.aruco.CharucoDetector(spec.board())
    corners, ids, _, _ = detector.detectBoard(img)
    if ids is None or len(ids) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(np.int64)


def _object_points(spec: CharucoSpec, ids: np.ndarray) -> np.ndarray:
    return np.asarray(spec.board().getChessboardCorners(), dtype=np.float64)[ids]


def board_pose(image: np.ndarray, spec: CharucoSpec, K: np.ndarray, dist: Sequence[float] = (0, 0, 0, 0, 0),
               min_corners: int = 6) -> np.ndarray:
    """T_cam_board [4, 4] from one image (solvePnP on the detected ChArUco corners); K in our
    convention (as in the rig file)."""
    import cv2

    pix, ids = detect_corners(image, spec)
    if len(ids) < min_corners:
        raise ConfigError(f"charuco: {len(ids)} board corners found, need at least {min_corners} "
                          f"(board out of view, blurred, or another dictionary?)")
    ok, rvec, tvec = cv2.solvePnP(_object_points(spec, ids), pix, opencv_K(K),
                                  np.asarray(dist, np.float64), flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ConfigError("charuco: solvePnP failed on the detected corners")
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def camera_extrinsics(T_cam_board: np.ndarray, T_world_board: np.ndarray) -> np.ndarray:
    """T_world_cam = T_world_board @ inv(T_cam_board)."""
    return np.asarray(T_world_board, np.float64) @ np.linalg.inv(np.asarray(T_cam_board, np.float64))


def calibrate_intrinsics(images: Sequence[np.ndarray], spec: CharucoSpec, min_corners: int = 8,
                         fix_distortion: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """(K [3, 3] in our convention, distortion [5], RMS reprojection error in px) from several views of the board
    (OpenCV calibrateCamera on the ChArUco corners). fix_distortion: estimate K only (a rectified
    depth stream, as a RealSense delivers, has no distortion)."""
    import cv2

    obj, img, size = [], [], None
    for im in images:
        im = np.asarray(im)
        size = (im.shape[1], im.shape[0])
        pix, ids = detect_corners(im, spec)
        if len(ids) >= min_corners:
            obj.append(_object_points(spec, ids).astype(np.float32))
            img.append(pix.astype(np.float32))
    if len(obj) < 3:
        raise ConfigError(f"charuco intrinsics: {len(obj)} usable views (>= {min_corners} corners), need at least 3")
    flags = 0
    if fix_distortion:
        flags |= (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    return project_K(K), dist.ravel()[:5], float(rms)


def render_board_view(spec: CharucoSpec, K: np.ndarray, T_cam_board: np.ndarray, width: int, height: int,
                      pixels_per_square: int = 120) -> np.ndarray:
    """A synthetic grey image [height, width] uint8 of the board seen by a pinhole camera (no
    distortion) at T_cam_board: the printed board warped by the plane homography
    H = K [r1 r2 t] S, with S mapping board-image pixels to board metres. For testing the
    calibration against a known pose; white background."""
    import cv2

    board_img = spec.image(pixels_per_square)
    m_per_px = spec.square_length / pixels_per_square
    # board image pixel centre (u + 0.5, v + 0.5) <-> board point; OpenCV warps pixel-centre indices
    S = np.array([[m_per_px, 0, 0.5 * m_per_px], [0, m_per_px, 0.5 * m_per_px], [0, 0, 1.0]])
    T = np.asarray(T_cam_board, np.float64)
    H = np.asarray(K, np.float64) @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ S
    # image pixel index (x, y) has its centre at (x + 0.5, y + 0.5) in the K convention
    shift = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1.0]])
    H = shift @ H
    return cv2.warpPerspective(board_img, H, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=255)


def calibrate_rig_extrinsics(rig, images: dict, spec: CharucoSpec, T_world_board: np.ndarray):
    """A copy of the rig whose cameras' T_world_cam come from one image each of the board lying at
    the known world pose T_world_board (images: camera name -> grey image). Cameras without an
    image keep their calibration; the intrinsics (K, dist) are the rig file's."""
    import copy

    out = copy.deepcopy(rig)
    unknown = sorted(set(images) - {c.name for c in out.cameras})
    if unknown:
        raise ConfigError(f"charuco: images for cameras {unknown} that the rig {rig.name} does not have")
    for cam in out.cameras:
        if cam.name in images:
            T_cam_board = board_pose(images[cam.name], spec, cam.K_array, cam.dist)
            cam.T_world_cam = camera_extrinsics(T_cam_board, T_world_board).tolist()
    out.validate()
    return out
