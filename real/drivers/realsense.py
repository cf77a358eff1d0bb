"""Intel RealSense depth camera (pyrealsense2, imported in connect): the depth stream of the device
named by the calibration's serial, at the calibration's size, scaled to metres by the device's depth
unit. The rig file's intrinsics are the depth stream's (`rs.video_stream_profile.get_intrinsics()`
gives them at install time; the ChArUco helper refines them); the stream is rectified, so dist = 0.
"""
from __future__ import annotations

import numpy as np

from crosshand.real.drivers.base import Camera, DriverError
from crosshand.real.perception.rig import CameraCalibration


class RealSenseCamera(Camera):
    def __init__(self, calibration: CameraCalibration, fps: int = 30, timeout_ms: int = 1000, infrared: bool = False):
        """infrared: also stream the left infrared imager (the depth stream's own viewpoint and
        intrinsics on a D4xx), for the ChArUco calibration of this camera."""
        self.calib = calibration
        self.name = calibration.name
        self.fps, self.timeout_ms, self.infrared = fps, timeout_ms, infrared
        self._pipe = None
        self._scale = calibration.depth_scale

    def connect(self) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError:
            raise DriverError("the RealSense driver needs pyrealsense2 (pip install pyrealsense2)") from None
        cfg = rs.config()
        if self.calib.serial:
            cfg.enable_device(self.calib.serial)
        cfg.enable_stream(rs.stream.depth, self.calib.width, self.calib.height, rs.format.z16, self.fps)
        if self.infrared:
            cfg.enable_stream(rs.stream.infrared, 1, self.calib.width, self.calib.height, rs.format.y8, self.fps)
        pipe = rs.pipeline()
        try:
            profile = pipe.start(cfg)
        except RuntimeError as e:
            raise DriverError(f"RealSense {self.name} (serial {self.calib.serial or 'any'}): cannot start the depth "
                              f"stream {self.calib.width} x {self.calib.height} @ {self.fps} Hz: {e}") from None
        self._scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._pipe = pipe

    def read_depth(self) -> np.ndarray:
        if self._pipe is None:
            raise DriverError(f"RealSense {self.name}: not connected")
        frames = self._pipe.wait_for_frames(self.timeout_ms)
        raw = np.asanyarray(frames.get_depth_frame().get_data())
        return (raw.astype(np.float32) * np.float32(self._scale)).reshape(self.calib.height, self.calib.width)

    def read_infrared(self) -> np.ndarray:
        """[H, W] uint8 image of the left infrared imager (connect with infrared=True)."""
        if self._pipe is None or not self.infrared:
            raise DriverError(f"RealSense {self.name}: connect with infrared=True to read infrared images")
        frames = self._pipe.wait_for_frames(self.timeout_ms)
        return np.asanyarray(frames.get_infrared_frame(1).get_data()).copy()

    def close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()
            self._pipe = None
