"""Bake a triangle mesh into a signed distance grid (warp mesh queries), cached on disk.

The grid lives in the mesh's own (local) frame: node (i, j, k) sits at origin + spacing * (i, j, k);
the box is the mesh's bounding box padded by `pad` on every side, so every point on the box
boundary is at least `pad` from the surface (what makes the outside-the-box fallback of
`crosshand.sim.sdf.volumes` conservative). Values are float32 metres, negative inside.

Distance: the closest point on the mesh (`wp.mesh_query_point_sign_winding_number`, BVH). Sign: the
generalized winding number (inside where > 0.5). The angle-weighted pseudo-normal sign
(`mesh_query_point_sign_normal`, faster) flipped on medial points of a box mesh in our tests, so it
is not used. An open (non-watertight) mesh is refused unless `allow_open=True`: the winding number
still gives a sensible inside for small holes, but the caller must say it accepts that. Many
decimated hand link meshes are open; their coacd convex pieces are watertight.

Cache: `crosshand.core.paths.cache_dir()/sdf/<key>.npz` (numpy arrays only, no pickle), where key is a
SHA-256 of the vertex and face bytes, spacing, pad, sign method and BAKE_VERSION.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crosshand.core.errors import AssetError, ConfigError

BAKE_VERSION = "1"
MAX_NODES = 256 ** 3  # 64 MiB of float32 per volume; beyond this the spacing is surely a unit slip


@dataclass(frozen=True)
class BakedSDF:
    """A signed distance grid in a mesh's local frame.

    values  [nx, ny, nz] float32, signed distance at node (i, j, k), metres, negative inside
    origin  [3] float64, local position of node (0, 0, 0)
    spacing node spacing, metres
    key     content hash of what was baked (the cache key)
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float
    key: str

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.values.shape)  # type: ignore[return-value]

    @property
    def upper(self) -> np.ndarray:
        """Local position of the last node (the box's upper corner)."""
        return self.origin + self.spacing * (np.asarray(self.shape) - 1)

    @property
    def bounding_radius(self) -> float:
        """Largest distance from the local origin to a point of the baked box."""
        corners = np.array([[a, b, c] for a in (self.origin[0], self.upper[0])
                            for b in (self.origin[1], self.upper[1]) for c in (self.origin[2], self.upper[2])])
        return float(np.linalg.norm(corners, axis=1).max())

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Trilinear interpolation at local points [N, 3] -> [N] (inside the box; clamped outside).

        A numpy twin of the Taichi sampler, for tests and CPU-side checks.
        """
        g = (np.asarray(points, np.float64) - self.origin) / self.spacing
        n = np.asarray(self.shape)
        g = np.clip(g, 0, n - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), n - 2)
        f = g - i0
        v = self.values.astype(np.float64)
        out = np.zeros(len(g))
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                         * (f[:, 2] if dz else 1 - f[:, 2]))
                    out += w * v[i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz]
        return out


def _validated_mesh(vertices: np.ndarray, faces: np.ndarray, name: str, allow_open: bool):
    """Checks the arrays and returns a processed trimesh (merged vertices, outward orientation)."""
    import trimesh

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise AssetError(f"mesh {name!r}: vertices must be a non-empty [N, 3] array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise AssetError(f"mesh {name!r}: faces must be a non-empty [M, 3] array, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise AssetError(f"mesh {name!r}: faces must be integer indices, got dtype {f.dtype}")
    if not np.all(np.isfinite(v)):
        raise AssetError(f"mesh {name!r}: {int((~np.isfinite(v)).any(1).sum())} vertices are NaN or inf")
    if f.min() < 0 or f.max() >= len(v):
        raise AssetError(f"mesh {name!r}: face indices must lie in [0, {len(v) - 1}], "
                         f"got [{f.min()}, {f.max()}]")
    mesh = trimesh.Trimesh(vertices=v, faces=f.astype(np.int64), process=True)
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise AssetError(f"mesh {name!r}: all {len(f)} faces are degenerate (zero area)")
    if not mesh.is_watertight:
        if not allow_open:
            raise AssetError(
                f"mesh {name!r} is not watertight ({len(mesh.faces)} faces, "
                f"{int(len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)))} open edges): "
                "its inside is ambiguous. Pass allow_open=True to sign by the generalized winding number, "
                "or use its coacd convex pieces")
    elif mesh.volume < 0:  # consistently wound but inside-out: the pseudo-normal sign would flip
        mesh.invert()
    return mesh


def cache_key(vertices: np.ndarray, faces: np.ndarray, spacing: float, pad: float, winding: bool) -> str:
    h = hashlib.sha256()
    h.update(f"sdf-bake-v{BAKE_VERSION}|{spacing!r}|{pad!r}|{int(winding)}|".encode())
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:32]


def bake_mesh_sdf(vertices: np.ndarray, faces: np.ndarray, spacing: float, pad: float | None = None, *,
                  allow_open: bool = False, name: str = "mesh", cache: bool = True,
                  cache_root: os.PathLike | None = None) -> BakedSDF:
    """Signed distance grid of a triangle mesh (vertices [N, 3] m, faces [M, 3] int) in its frame.

    spacing: node spacing (m); half the MPM grid's dx is a good default for colliders.
    pad: margin around the bounding box (m); default 3 * spacing. It must be at least the contact
      layer of whatever samples the grid (see `crosshand.sim.effects.colliders`), which checks it.
    """
    if not (np.isfinite(spacing) and spacing > 0):
        raise ConfigError(f"mesh {name!r}: SDF spacing must be a positive length in metres, got {spacing}")
    pad = 3.0 * spacing if pad is None else float(pad)
    if not (np.isfinite(pad) and pad >= 0):
        raise ConfigError(f"mesh {name!r}: SDF pad must be >= 0 m, got {pad}")
    winding = bool(allow_open)
    v_in = np.asarray(vertices, dtype=np.float64)
    f_in = np.asarray(faces)
    key = None
    if cache and v_in.ndim == 2 and f_in.ndim == 2 and np.issubdtype(f_in.dtype, np.integer):
        key = cache_key(v_in, f_in, float(spacing), pad, winding)
        path = _cache_path(key, cache_root)
        if path.exists():
            hit = _load(path, key)
            if hit is not None:
                return hit
    mesh = _validated_mesh(v_in, f_in, name, allow_open)
    lo = mesh.bounds[0] - pad
    extent = mesh.bounds[1] + pad - lo
    dims = np.maximum(np.ceil(extent / spacing).astype(np.int64) + 1, 2)
    if int(np.prod(dims)) > MAX_NODES:
        raise ConfigError(f"mesh {name!r}: baking {dims.tolist()} nodes at spacing {spacing} m exceeds "
                          f"{MAX_NODES} (mesh extent {np.round(extent, 4).tolist()} m: wrong units or spacing?)")
    # centre the node lattice on the padded box so the padding is symmetric
    lo = lo - 0.5 * ((dims - 1) * spacing - extent)
    values = _bake_with_warp(mesh, lo, float(spacing), dims)
    baked = BakedSDF(values=values, origin=lo.astype(np.float64), spacing=float(spacing),
                     key=key or cache_key(v_in, f_in, float(spacing), pad, winding))
    if cache:
        _save(_cache_path(baked.key, cache_root), baked)
    return baked


def bake_mesh_file(path: os.PathLike, spacing: float, pad: float | None = None, *, scale: float = 1.0,
                   allow_open: bool = False, cache: bool = True) -> BakedSDF:
    """Load a mesh file (obj, stl, ...) with trimesh, scale it (URDF mesh scale), bake it."""
    import trimesh

    p = Path(path)
    if not p.exists():
        raise AssetError(f"mesh file missing: {p}")
    mesh = trimesh.load(p, force="mesh")
    return bake_mesh_sdf(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces), spacing, pad,
                         allow_open=allow_open, name=p.name, cache=cache)


def _bake_with_warp(mesh, lo: np.ndarray, spacing: float, dims: np.ndarray) -> np.ndarray:
    import warp as wp

    # before init: no banner on every bake (warp >= 1.10 has log levels; older ones `quiet`)
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    else:
        wp.config.quiet = True
    from crosshand.sim.sdf import _warp_bake

    wp.init()
    # Bakes are one-off and cached; the CPU device keeps them out of the simulation GPU's way.
    with wp.ScopedDevice("cpu"):
        wmesh = wp.Mesh(points=wp.array(np.asarray(mesh.vertices, np.float32), dtype=wp.vec3),
                        indices=wp.array(np.asarray(mesh.faces, np.int32).ravel(), dtype=wp.int32),
                        support_winding_number=True)
        n = int(np.prod(dims))
        max_dist = float(np.linalg.norm(dims * spacing)) * 2.0 + 1.0
        args = [wmesh.id, wp.vec3(*lo.astype(np.float32)), spacing, int(dims[1]), int(dims[2]), max_dist]
        out = wp.zeros(n, dtype=wp.float32)
        wp.launch(_warp_bake.bake_pseudo_normal, dim=n, inputs=[*args, out])
        values = out.numpy().reshape(tuple(int(d) for d in dims)).astype(np.float32)

        def winding(flat: np.ndarray) -> np.ndarray:
            res = wp.zeros(len(flat), dtype=wp.float32)
            wp.launch(_warp_bake.bake_winding, dim=len(flat),
                      inputs=[*args, wp.array(flat.astype(np.int32), dtype=wp.int32), res])
            return res.numpy()

        values = repair_signs(values, spacing, winding)
    if not np.all(np.isfinite(values)):
        raise AssetError("SDF bake produced non-finite values (degenerate mesh?)")
    return values


def sign_inconsistent(values: np.ndarray, spacing: float) -> np.ndarray:
    """Nodes [nx, ny, nz] bool whose sign contradicts a 6-neighbour's.

    If two nodes a distance h apart have opposite signs, the surface crosses the segment between
    them, so |d_a| + |d_b| <= h (the SDF is 1-Lipschitz). A pair breaking that has a wrong sign.
    """
    bad = np.zeros(values.shape, bool)
    inside = values < 0
    mag = np.abs(values)
    tol = 1.001 * spacing + 1e-7
    for ax in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[ax] = slice(None, -1)
        hi[ax] = slice(1, None)
        m = (inside[tuple(lo)] != inside[tuple(hi)]) & (mag[tuple(lo)] + mag[tuple(hi)] > tol)
        bad[tuple(lo)] |= m
        bad[tuple(hi)] |= m
    return bad


def _dilate6(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    for ax in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[ax] = slice(None, -1)
        hi[ax] = slice(1, None)
        out[tuple(lo)] |= mask[tuple(hi)]
        out[tuple(hi)] |= mask[tuple(lo)]
    return out


def repair_signs(values: np.ndarray, spacing: float, winding, max_rounds: int = 10000) -> np.ndarray:
    """Re-sign by the winding number the nodes the pseudo-normal got wrong.

    The pseudo-normal sign fails at ties (medial points equidistant from two faces: measured on the
    mid-plane of a box mesh) and in whole regions near the holes of an open mesh. Such errors show
    as Lipschitz-inconsistent sign changes (`sign_inconsistent`); those nodes are recomputed with
    the winding number (`winding(flat indices) -> signed distances`), and wherever that flips a
    sign the front moves on to the node's neighbours, until nothing changes. Cost: the winding
    query runs only on the wrong regions and their rim instead of the whole grid.
    """
    values = values.copy()
    trusted = np.zeros(values.shape, bool)
    cand = sign_inconsistent(values, spacing)
    for _ in range(max_rounds):
        cand &= ~trusted
        if not cand.any():
            break
        flat = np.flatnonzero(cand)
        new = winding(flat)
        old = values.ravel()[flat]
        values.ravel()[flat] = new
        trusted.ravel()[flat] = True
        flipped = np.zeros(values.shape, bool)
        flipped.ravel()[flat[(new < 0) != (old < 0)]] = True
        cand = _dilate6(flipped) | sign_inconsistent(values, spacing)
    return values


def _cache_path(key: str, root: os.PathLike | None) -> Path:
    if root is None:
        from crosshand.core.paths import cache_dir

        root = cache_dir() / "sdf"
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    return root / f"{key}.npz"


def _save(path: Path, baked: BakedSDF) -> None:
    from crosshand.core.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a reader never sees half a file
        np.savez(f, values=baked.values, origin=baked.origin, spacing=np.float64(baked.spacing),
                 version=np.array(BAKE_VERSION))


def _load(path: Path, key: str) -> BakedSDF | None:
    """The cached bake, or None when the file is unreadable or from another BAKE_VERSION (re-bake)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["version"]) != BAKE_VERSION:
                return None
            return BakedSDF(values=z["values"], origin=z["origin"], spacing=float(z["spacing"]), key=key)
    except (OSError, KeyError, ValueError, EOFError):
        return None
