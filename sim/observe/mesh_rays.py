"""Depth of triangle meshes (hand links) along pixel rays, by BVH ray casting in warp.

Used for occlusion: an object point seen at depth z through a pixel is hidden when a hand mesh
crosses the same pixel ray nearer than z. Only the pixels that see the object are cast (a few
thousand rays per camera), so the cost is one BVH build per frame plus those rays.
"""
from __future__ import annotations

import functools

import numpy as np

from crosshand.sim.observe.camera import PinholeCamera


@functools.lru_cache(maxsize=1)
def warp_runtime():
    """The warp module, initialised once without its banner (every warp user of the project)."""
    import warp as wp

    # before init: no banner (warp >= 1.10 has log levels; older ones `quiet`)
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    else:
        wp.config.quiet = True
    wp.init()
    return wp


def warp_mesh(vertices: np.ndarray, faces: np.ndarray, device: str = "cpu"):
    """A warp BVH mesh of vertices [V, 3] and triangles [F, 3]."""
    wp = warp_runtime()
    return wp.Mesh(points=wp.array(np.asarray(vertices, np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(np.asarray(faces, np.int32).ravel(), dtype=wp.int32, device=device))


def _warp():
    from crosshand.sim.observe import _warp_rays

    return warp_runtime(), _warp_rays


def mesh_depth(cam: PinholeCamera, pix: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
               device: str = "cpu") -> np.ndarray:
    """Depth z (camera frame, m) of the first hit of mesh (vertices [V, 3] world, faces [F, 3]) along
    the rays through flat pixels `pix` [M]; +inf where a ray misses the mesh."""
    pix = np.asarray(pix, dtype=np.int64)
    out = np.full(len(pix), np.inf)
    faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if len(pix) == 0 or len(faces) == 0:
        return out
    wp, kernels = _warp()
    origins, dirs = cam.pixel_rays_world(pix)
    mesh = warp_mesh(vertices, faces, device)
    s_max = float(cam.far) * 10.0
    s = wp.zeros(len(pix), dtype=float, device=device)
    wp.launch(kernels.cast_rays, dim=len(pix), device=device,
              inputs=[mesh.id, wp.array(origins.astype(np.float32), dtype=wp.vec3, device=device),
                      wp.array(dirs.astype(np.float32), dtype=wp.vec3, device=device), s_max, s])
    s = s.numpy().astype(np.float64)
    hit = s < s_max
    # z = s * (unit ray direction's z component in the camera frame)
    d_cam = cam.pixel_directions_cam(pix)
    dz = 1.0 / np.linalg.norm(d_cam, axis=1)
    out[hit] = s[hit] * dz[hit]
    return out
