"""Object memory across frames: what no camera can see now is kept from the frame before.

A hand working on the object stands between it and the cameras: on the simulated Ability hand's
4-camera ring the fingers hide the dough from two cameras at the start, and as the palm lifts off
beside the pressed dough half of the dough is behind the hand in every camera (the hand's pixels
are cleared exactly; the object's hidden half is simply not measured). A single-frame perception
then returns half a dough. Multi-view fusion keeps evidence instead (the rule of volumetric fusion
of depth images, e.g. KinectFusion's TSDF update): a frame changes the object only where it says
something about it. For a point p of the previous frame's cleaned object cloud and a camera that
has p in its image (depth z_p along the ray through p's pixel, measured depth m there, 0 = no return):

    m > z_p + tol          free space seen through p: the object left p          -> p is dropped
    |m - z_p| <= tol       p seen again: the new frame has its own point there    -> p is dropped
    m < z_p - tol, m = 0   something in front of p (the hand, the object itself), or no return: no evidence

p is carried into this frame's cloud only when no camera gives evidence about it, and it is not
inside the hand (posed by FK of the measured joints: a point the hand now occupies is one the hand
pushed away, however well hidden). `tol` covers both depths' noise: the measured one and the one
p was measured with (two D435 readings at 0.55 m: sigma ~1.6 mm each, so ~2.3 mm on the difference)
plus the sensor's 1 mm quantisation; 6 mm keeps false "hidden" verdicts under 1e-2 of the seen points.

What memory cannot know: the object moving where no camera sees it (under the palm while it
presses). The carried points then hold the last seen shape, minus what the hand occupies.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np


def evidence(points: np.ndarray, depths: Sequence[np.ndarray], cameras: Sequence, tolerance: float) -> np.ndarray:
    """[N] bool: some camera sees the point again or sees through it (module doc), i.e. its pixel
    has a return no nearer than the point's own depth less `tolerance`."""
    points = np.asarray(points, np.float64)
    told = np.zeros(len(points), dtype=bool)
    for depth, cam in zip(depths, cameras):
        uv, z = cam.project(points)
        with np.errstate(invalid="ignore"):
            u, v = np.floor(uv[:, 0]), np.floor(uv[:, 1])
            inside = (z > cam.near) & (z < cam.far) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        idx = np.flatnonzero(inside)
        m = np.asarray(depth, np.float64)[v[idx].astype(np.int64), u[idx].astype(np.int64)]
        returned = np.isfinite(m) & (m > cam.near) & (m < cam.far)
        told[idx[returned & (m >= z[idx] - tolerance)]] = True
    return told


def _warp():
    from crosshand.real.perception import _warp_inside
    from crosshand.sim.observe.mesh_rays import warp_runtime

    return warp_runtime(), _warp_inside


def signed_distance_to_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                            max_dist: float = 1.0) -> np.ndarray:
    """[N] signed distance (m, negative inside) of world points to a mesh of closed pieces
    (vertices [V, 3], faces [F, 3]); max_dist where the mesh is farther."""
    points = np.asarray(points, np.float32).reshape(-1, 3)
    out = np.full(len(points), float(max_dist))
    faces = np.asarray(faces, np.int32).reshape(-1, 3)
    if len(points) == 0 or len(faces) == 0:
        return out
    from crosshand.sim.observe.mesh_rays import warp_mesh

    wp, kernels = _warp()
    mesh = warp_mesh(vertices, faces, "cpu")
    d = wp.zeros(len(points), dtype=float, device="cpu")
    wp.launch(kernels.signed_distance, dim=len(points), device="cpu",
              inputs=[mesh.id, wp.array(points, dtype=wp.vec3, device="cpu"), float(max_dist), d])
    return d.numpy().astype(np.float64)


def carried(points: np.ndarray, depths: Sequence[np.ndarray], cameras: Sequence, tolerance: float,
            hand_mesh: Optional[tuple[np.ndarray, np.ndarray]] = None, hand_margin: float = 0.0) -> np.ndarray:
    """[N] bool: the previous frame's object points to carry into this frame (module doc): no camera
    gives evidence about them and (with the posed hand mesh) they lie farther than hand_margin
    outside the hand."""
    keep = ~evidence(points, depths, cameras, tolerance)
    if hand_mesh is not None and keep.any():
        idx = np.flatnonzero(keep)
        keep[idx] = signed_distance_to_mesh(np.asarray(points)[idx], hand_mesh[0], hand_mesh[1]) > hand_margin
    return keep
