"""Depth images of a simulator scene, as a RealSense on the rig would deliver them.

The object is the union of balls around its particles (crosshand.sim.observe.spheres: the surface
an MPM body ends at), the table is the plane z = table_z over a square of `table_half_size`, the
hand is its link meshes posed by FK (crosshand.sim.observe.hand_mesh / mesh_rays). Per pixel the
nearest of the three wins (a z-buffer), then the sensor's errors (crosshand.sim.observe.DepthNoise:
axial noise sigma_a + sigma_b z^2, outliers, dropout) and the device's depth unit (a D435 reports
integer millimetres: `depth_unit`) are applied. 0 marks a pixel without a return.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from crosshand.sim.observe.noise import DepthNoise


@dataclass
class SimDepthConfig:
    surface_radius: float = 0.003         # m: ball radius of an object particle (about half the particle spacing)
    table_z: float = 0.0                  # m
    table_half_size: float = 0.4          # m: the table is the square |x|, |y| <= this
    noise: DepthNoise = field(default_factory=DepthNoise)
    depth_unit: float = 0.001             # m: depths are rounded to this (0: no quantisation)


def render_depth(cam, object_points: Optional[np.ndarray], cfg: SimDepthConfig, rng: np.random.Generator,
                 hand_mesh: Optional[tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
    """One camera's depth image [H, W] float32 (m, 0 = no return) of the scene."""
    from crosshand.sim.observe.spheres import render_spheres

    H, W = cam.height, cam.width
    z = np.full(H * W, np.inf)
    # table: the ray through each pixel centre meets z = table_z at s = (table_z - eye_z) / d_z
    pix = np.arange(H * W)
    d_cam = cam.pixel_directions_cam(pix)  # z component 1: scaling by depth gives the point
    d_world = d_cam @ cam.T_world_cam[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (cfg.table_z - cam.eye[2]) / d_world[:, 2]
    hit = np.isfinite(s) & (s > 0)
    p = cam.eye + s[:, None] * d_world
    hit &= np.all(np.abs(p[:, :2]) <= cfg.table_half_size, axis=1)
    z[hit] = s[hit]  # d_cam has z = 1, so the ray parameter is the depth
    if object_points is not None and len(object_points):
        hits = render_spheres(cam, object_points, cfg.surface_radius)
        z[hits.pix] = np.minimum(z[hits.pix], hits.depth)
    if hand_mesh is not None:
        from crosshand.sim.observe.mesh_rays import mesh_depth

        # only the pixels inside the image box of the mesh's vertices can see it (a triangle lies in
        # the convex hull of its corners); all of them when a vertex is behind the camera
        uv, zv = cam.project(np.asarray(hand_mesh[0], np.float64))
        if np.all(zv > 1e-6):
            u0, v0 = np.clip(np.floor(uv.min(0)).astype(int) - 1, 0, [W - 1, H - 1])
            u1, v1 = np.clip(np.ceil(uv.max(0)).astype(int) + 1, 0, [W - 1, H - 1])
            vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
            box = (vv * W + uu).ravel()
        else:
            box = pix
        z[box] = np.minimum(z[box], mesh_depth(cam, box, hand_mesh[0], hand_mesh[1]))
    seen = np.isfinite(z) & (z > cam.near) & (z < cam.far)
    out = np.zeros(H * W)
    measured, kept = cfg.noise.apply(z[seen], rng)
    vals = np.where(kept, measured, 0.0)
    if cfg.depth_unit > 0:
        vals = np.round(vals / cfg.depth_unit) * cfg.depth_unit
    out[seen] = vals
    out[(out < cam.near) | (out > cam.far)] = 0.0
    return out.reshape(H, W).astype(np.float32)
