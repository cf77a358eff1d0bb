"""Link meshes of generated hands: capsules of elliptical cross-section and rounded convex palms.

Every mesh is a convex hull (qhull via trimesh), so it is its own convex decomposition: SAPIEN can
use it as one convex collision shape and coacd has nothing to split. Mass properties come from
the closed mesh and a uniform density, so mass, centre of mass and inertia are consistent by
construction (divergence-theorem integrals over the triangles, trimesh.Trimesh.mass_properties).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from crosshand.core.errors import AssetError

SPHERE_SUBDIVISIONS = 2          # icosphere level per cap: 162 vertices, ~1.5 mm chord error at r=1 cm


@lru_cache(maxsize=4)
def _unit_sphere(subdivisions: int) -> np.ndarray:
    import trimesh

    return np.asarray(trimesh.creation.icosphere(subdivisions=subdivisions).vertices, float)


def convex_hull(points: np.ndarray):
    """Closed convex trimesh of `points` [N,3]; AssetError when the points are degenerate."""
    import trimesh

    try:
        mesh = trimesh.convex.convex_hull(np.asarray(points, float))
    except Exception as e:  # qhull raises on flat or too few points
        raise AssetError(f"convex hull failed: {e}") from None
    if not mesh.is_watertight or mesh.volume <= 0:
        raise AssetError("convex hull is not a closed solid")
    # Round to the precision the OBJ files are written with (0.1 um), so the URDF's mass
    # properties are exactly those of the mesh the simulator loads.
    return trimesh.Trimesh(np.round(mesh.vertices, 7), mesh.faces, process=False)


def capsule_mesh(length: float, breadth: float, depth: float, taper: float = 1.0,
                 tip: bool = False, subdivisions: int = SPHERE_SUBDIVISIONS):
    """Segment mesh in its frame (proximal joint at the origin, +z along the segment).

    The hull of two ellipsoids (semi-axes depth/2 in x, breadth/2 in y, breadth/2 in z) centred on
    the proximal and distal joints; the distal one scaled by `taper`. With `tip` the distal
    ellipsoid is moved back so its cap ends exactly at z = length (the fingertip).
    """
    s = _unit_sphere(subdivisions)
    r0 = np.array([depth / 2, breadth / 2, breadth / 2])
    r1 = r0 * taper
    z1 = length - r1[2] if tip else length
    if z1 <= 0:
        raise AssetError(f"segment of length {length} m is shorter than its tip radius {r1[2]} m")
    pts = np.concatenate([s * r0, s * r1 + np.array([0.0, 0.0, z1])])
    return convex_hull(pts)


def rounded_hull_mesh(points: np.ndarray, radius: float, subdivisions: int = 1):
    """Convex hull of spheres of `radius` centred at `points` [N,3] (a rounded box for 8 corners)."""
    s = _unit_sphere(subdivisions) * radius
    p = np.asarray(points, float)
    return convex_hull((p[:, None, :] + s[None]).reshape(-1, 3))


@dataclass
class MassProperties:
    mass: float           # kg
    com: np.ndarray       # [3] m
    inertia: np.ndarray   # [3,3] kg m^2 about the com, mesh-frame axes


def mass_properties(mesh, density: float) -> MassProperties:
    """Mass, centre of mass and inertia of a closed mesh of uniform `density` (kg/m^3)."""
    if not mesh.is_watertight:
        raise AssetError("mass properties need a closed (watertight) mesh")
    m = mesh.copy()
    m.density = float(density)
    mp = m.mass_properties
    I = np.asarray(mp["inertia"], float)
    I = 0.5 * (I + I.T)
    return MassProperties(float(mp["mass"]), np.asarray(mp["center_mass"], float), I)


def point_mass_properties(mass: float = 1e-4, radius: float = 0.004) -> MassProperties:
    """Tiny solid-sphere inertial for geometry-free links (joint intermediates, fingertip sites).

    PhysX needs a positive mass and inertia on every link; 0.1 g on a 4 mm sphere is ~1/30 of the
    lightest phalanx, small enough not to change the dynamics, large enough for the solver.
    """
    i = 0.4 * mass * radius ** 2
    return MassProperties(mass, np.zeros(3), np.eye(3) * i)


def convex_contains(mesh, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """[N] bool: points strictly inside the convex `mesh` by more than `margin` (m)."""
    n = np.asarray(mesh.face_normals, float)
    d = np.einsum("ij,ij->i", n, np.asarray(mesh.triangles_center, float))
    signed = np.asarray(points, float) @ n.T - d[None]      # [N, F] <= 0 inside each face plane
    return np.all(signed < -margin, axis=1)
