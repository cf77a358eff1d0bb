"""Virtual depth cameras: what a calibrated multi-view RGB-D rig measures of a particle scene.

    from crosshand.sim.observe import DepthObserver, ObserverConfig
    obs = DepthObserver(ObserverConfig(cameras=ring_cameras(4)))
    frame = obs.observe(object_particles, rng, hand_mesh=(V, F))   # frame.points [count, 3]

numpy only at import time (warp is imported when a hand mesh is first ray-cast). Conventions
(OpenCV camera axes, depth = z, extrinsics camera -> world) are in camera.py.
"""
from crosshand.sim.observe.camera import CameraPose, DepthCameraConfig, Intrinsics, PinholeCamera
from crosshand.sim.observe.noise import DepthNoise
from crosshand.sim.observe.observer import (DepthObserver, FrameObservation, ObserverConfig, extrinsic_offset, resample,
                                  ring_cameras, voxel_thin)
from crosshand.sim.observe.spheres import SphereHits, render_spheres

__all__ = ["CameraPose", "DepthCameraConfig", "Intrinsics", "PinholeCamera", "DepthNoise", "DepthObserver",
           "FrameObservation", "ObserverConfig", "extrinsic_offset", "resample", "ring_cameras", "voxel_thin",
           "SphereHits", "render_spheres"]
