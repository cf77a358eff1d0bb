"""Surface reconstruction from an oriented cloud and sampling of the surface.

Two reconstructions of the same Poisson problem (Kazhdan, Bolitho, Hoppe 2006): find the
indicator chi (1 inside, 0 outside) whose gradient best matches the inward normal field V,
i.e. solve  lap chi = div V,  and take the surface at the iso-value chi = mean chi(samples).

- `open3d` (optional extra): screened Poisson on an adaptive octree
  (`TriangleMesh.create_from_point_cloud_poisson`), low-density vertices trimmed, then the mesh
  sampled uniformly by area.
- `grid` (numpy + scipy, always available): the same equation on a regular grid of spacing h:
  V splatted trilinearly and smoothed by a Gaussian of one cell (Kazhdan's smoothing filter),
  div V by central differences, chi by the discrete sine transform (chi = 0 on the box border, a
  margin of empty cells away from the object), and the surface sampled where chi - iso changes
  sign along a grid edge (the crossing, by linear interpolation: the vertices marching cubes would
  make). One sample per crossing edge is ~1 per h^2 of surface; FPS evens it out afterwards.
Both trim the surface to within `trim` of the measured cloud (Poisson closes unseen parts with
smooth caps that no camera supports; the bottom is closed explicitly by `table_footprint`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.core.errors import ConfigError

METHODS = ("grid", "open3d")


def open3d_available() -> bool:
    """open3d imports (it needs the system's libusb-1.0 besides the wheel)."""
    try:
        import open3d  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def table_footprint(points: np.ndarray, table_z: float, spacing: float) -> np.ndarray:
    """Points [M, 3] on the table (z = table_z) covering the object's footprint: the object rests on
    the table, so its unseen bottom face is the table inside the outline of the object seen from
    above. The cloud's xy is rasterised at `spacing`, closed (one cell) and hole-filled; one point
    per cell centre."""
    from scipy import ndimage

    if len(points) == 0:
        return np.zeros((0, 3))
    lo = points[:, :2].min(0) - 2 * spacing
    ij = np.floor((points[:, :2] - lo) / spacing).astype(np.int64)
    shape = ij.max(0) + 3
    occ = np.zeros(shape, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    occ = ndimage.binary_fill_holes(ndimage.binary_closing(occ, iterations=1))
    cells = np.argwhere(occ)
    xy = lo + (cells + 0.5) * spacing
    return np.column_stack([xy, np.full(len(xy), table_z)])


def _trilinear(grid_lo: np.ndarray, h: float, shape: tuple[int, int, int], points: np.ndarray):
    """Corner indices [N, 8, 3] and weights [N, 8] of trilinear interpolation at points."""
    g = (points - grid_lo) / h
    i0 = np.clip(np.floor(g).astype(np.int64), 0, np.asarray(shape) - 2)
    f = g - i0
    idx, w = [], []
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                idx.append(i0 + np.array([dx, dy, dz]))
                w.append((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1]) * (f[:, 2] if dz else 1 - f[:, 2]))
    return np.stack(idx, 1), np.stack(w, 1)


def _solve_poisson_dst(rhs: np.ndarray, h: float) -> np.ndarray:
    """lap chi = rhs on the grid's interior nodes, chi = 0 beyond the border (7-point Laplacian):
    diagonal in the type-I sine basis with eigenvalues sum_axes (2 cos(pi k / (n + 1)) - 2) / h^2."""
    from scipy.fft import dstn, idstn

    lam = np.zeros(rhs.shape)
    for axis, n in enumerate(rhs.shape):
        k = np.arange(1, n + 1)
        e = (2.0 * np.cos(np.pi * k / (n + 1)) - 2.0) / h ** 2
        shape = [1, 1, 1]
        shape[axis] = n
        lam = lam + e.reshape(shape)
    return idstn(dstn(rhs, type=1) / lam, type=1)


@dataclass
class IndicatorGrid:
    """The solved indicator on grid nodes lo + ijk * h; the object is chi > iso."""
    lo: np.ndarray   # [3] m
    h: float         # m
    chi: np.ndarray  # [nx, ny, nz]
    iso: float

    def surface_samples(self) -> np.ndarray:
        """[M, 3] points where chi - iso changes sign along a grid edge (linear interpolation)."""
        s = self.chi - self.iso
        out = []
        for axis in range(3):
            a = [slice(None)] * 3
            b = [slice(None)] * 3
            a[axis], b[axis] = slice(0, -1), slice(1, None)
            sa, sb = s[tuple(a)], s[tuple(b)]
            cross = np.argwhere((sa > 0) != (sb > 0))
            if len(cross) == 0:
                continue
            va, vb = sa[tuple(cross.T)], sb[tuple(cross.T)]
            p = self.lo + cross * self.h
            p[:, axis] += va / (va - vb) * self.h
            out.append(p)
        return np.concatenate(out) if out else np.zeros((0, 3))

    def interior_samples(self) -> np.ndarray:
        """[M, 3] grid nodes inside the object (chi > iso): a volume filling of the closed surface."""
        return self.lo + np.argwhere(self.chi > self.iso) * self.h


def poisson_grid(points: np.ndarray, normals: np.ndarray, h: float, margin: int = 4) -> IndicatorGrid:
    """The grid Poisson reconstruction's indicator (see the module doc)."""
    from scipy import ndimage

    lo = points.min(0) - margin * h
    shape = tuple(int(s) for s in np.ceil((points.max(0) + margin * h - lo) / h).astype(int) + 1)
    if int(np.prod(shape)) > 8_000_000:
        raise ConfigError(f"poisson grid of {shape} cells at h = {h} m is too large: raise surface.grid_spacing "
                          f"or crop the workspace tighter")
    idx, w = _trilinear(lo, h, shape, points)
    V = np.zeros(shape + (3,))
    for c in range(8):  # inward normals, weighted by the trilinear weights
        np.add.at(V, (idx[:, c, 0], idx[:, c, 1], idx[:, c, 2]), -normals * w[:, c:c + 1])
    V /= h ** 3  # a density: normal per unit volume, so chi jumps by about 1 across the surface
    # ... times the area each sample stands for: the mean spacing of the cloud squared
    from scipy.spatial import cKDTree

    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    V *= spacing ** 2
    for c in range(3):
        V[..., c] = ndimage.gaussian_filter(V[..., c], sigma=1.0, mode="constant")
    div = sum(np.gradient(V[..., c], h, axis=c) for c in range(3))
    chi = _solve_poisson_dst(div, h)
    iso = float((chi[idx[:, :, 0], idx[:, :, 1], idx[:, :, 2]] * w).sum(1).mean())
    return IndicatorGrid(lo, h, chi, iso)


def poisson_open3d(points: np.ndarray, normals: np.ndarray, depth: int, n_samples: int,
                   density_quantile: float, seed: int) -> np.ndarray:
    """Surface samples [n_samples, 3] of open3d's screened Poisson mesh (optional extra)."""
    try:
        import open3d as o3d
    except (ImportError, OSError) as e:
        raise ConfigError(f"surface.method = open3d needs the optional extra open3d (pip install open3d-cpu; "
                          f"on Linux also the system's libusb-1.0): {e}") from None
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.normals = o3d.utility.Vector3dVector(normals)
    mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=depth)
    dens = np.asarray(dens)
    if density_quantile > 0 and len(dens):
        mesh.remove_vertices_by_mask(dens < np.quantile(dens, density_quantile))
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    if len(F) == 0:
        raise ConfigError("open3d Poisson produced an empty mesh (too few points?)")
    face, bary = sample_faces(V, F, n_samples, np.random.default_rng(seed))
    return barycentric_points(V, F, face, bary)


def sample_faces(V: np.ndarray, F: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform by area on a triangle mesh: (face index [n], barycentric weights [n, 3]).
    Uniform in a triangle: with u, v ~ U(0, 1) folded into u + v <= 1, weights (1 - u - v, u, v)."""
    tri = V[F]  # [F, 3, 3]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise ConfigError("surface sampling: the mesh has zero area")
    face = rng.choice(len(F), size=n, p=area / total)
    u, v = rng.random(n), rng.random(n)
    fold = u + v > 1
    u[fold], v[fold] = 1 - u[fold], 1 - v[fold]
    return face, np.column_stack([1 - u - v, u, v])


def barycentric_points(V: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """[n, 3] points sum_k bary[:, k] V[F[face, k]] (V [Nv, 3] or [..., Nv, 3])."""
    tri = np.asarray(V)[..., np.asarray(F)[face], :]  # [..., n, 3, 3]
    return np.einsum("...nkd,nk->...nd", tri, bary)


def farthest_points(points: np.ndarray, count: int, start: int = 0) -> np.ndarray:
    """Indices [count] of a farthest point sampling (fpsample) from point `start`."""
    import fpsample

    if len(points) < count:
        raise ConfigError(f"farthest point sampling: {len(points)} surface points, fewer than the {count} asked for")
    return np.asarray(fpsample.fps_sampling(np.ascontiguousarray(points, dtype=np.float64), count,
                                            start_idx=int(start)), dtype=np.int64)
