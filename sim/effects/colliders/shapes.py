"""Collider shape specs (config side): what each shape is, its size, friction and initial pose.

One `ShapeSpec` per rigid shape. Kinds and their sizes (metres, local frame, origin at the centre):
  plane     the half space z < 0 of the local frame (normal +z); no size
  box       half_extents (3)
  sphere    radius
  capsule   radius, half_length (of the core segment along local z)
  cylinder  radius, half_length (half height along local z, flat caps)
  mesh      mesh: a triangle mesh file (obj/stl/... via trimesh, or an .npz with `vertices` and
            `faces`), absolute or relative to the hand asset root, scaled by mesh_scale; baked
            into a signed distance grid in the mesh's own frame (which is the shape's frame)
The shape's origin (its pose position) is the reference point of its reaction torque.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from crosshand.core.errors import AssetError, ConfigError

KINDS = ("plane", "box", "sphere", "capsule", "cylinder", "mesh")


@dataclass
class ShapeSpec:
    kind: str = "box"
    name: Optional[str] = None                              # default: "<kind><index>"
    half_extents: Optional[tuple[float, float, float]] = None  # box [m]
    radius: Optional[float] = None                          # sphere, capsule, cylinder [m]
    half_length: Optional[float] = None                     # capsule, cylinder [m]
    mesh: Optional[str] = None                              # mesh file (see module doc)
    mesh_scale: float = 1.0                                 # e.g. 0.001 for a mesh in mm
    allow_open: bool = False                                # accept a non-watertight mesh (winding sign)
    spacing: Optional[float] = None                         # SDF node spacing [m]; None: grid dx / 2
    mu: float = 0.5                                         # Coulomb friction [-]; .inf: sticky, 0: slip
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # initial pose, world [m]
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # wxyz
    active: bool = True                                     # initial per-scene flag of this shape
    group: Optional[str] = None                             # broad-phase group: consecutive shapes of
                                                            # one group (a link's pieces) are tested
                                                            # against their common sphere first

    def label(self, index: int) -> str:
        return f"shapes[{index}] ({self.kind} {self.name!r})" if self.name else f"shapes[{index}] ({self.kind})"

    def validate(self, index: int) -> None:
        where = self.label(index)
        if self.kind not in KINDS:
            raise ConfigError(f"{where}: unknown kind {self.kind!r}; known kinds: {', '.join(KINDS)}")

        def positive(name: str, value, n: int = 1) -> None:
            vals = np.atleast_1d(np.asarray(value if value is not None else [np.nan] * n, dtype=float))
            if vals.shape != (n,) or not np.all(np.isfinite(vals)) or np.any(vals <= 0):
                raise ConfigError(f"{where}: {name} must be {n if n > 1 else 'a'} positive finite "
                                  f"length{'s' if n > 1 else ''} [m], got {value}")

        if self.kind == "box":
            positive("half_extents", self.half_extents, 3)
        if self.kind in ("sphere", "capsule", "cylinder"):
            positive("radius", self.radius)
        if self.kind in ("capsule", "cylinder"):
            positive("half_length", self.half_length)
        if self.kind == "mesh":
            if not self.mesh:
                raise ConfigError(f"{where}: a mesh shape needs `mesh` (a mesh file)")
            positive("mesh_scale", self.mesh_scale)
            if self.spacing is not None:
                positive("spacing", self.spacing)
        if not (self.mu >= 0) or math.isnan(self.mu):  # inf is allowed: sticky
            raise ConfigError(f"{where}: mu must be >= 0 (or .inf for sticky), got {self.mu}")
        check_pose(np.asarray(self.position, float), np.asarray(self.quaternion, float), where)

    def params(self) -> np.ndarray:
        """The vec4 the analytic SDFs read (see crosshand.sim.sdf.primitives)."""
        if self.kind == "box":
            return np.array([*self.half_extents, 0.0])
        if self.kind == "sphere":
            return np.array([self.radius, 0.0, 0.0, 0.0])
        if self.kind in ("capsule", "cylinder"):
            return np.array([self.radius, self.half_length, 0.0, 0.0])
        return np.zeros(4)

    def bounding_radius(self) -> float:
        """Radius about the origin outside which the shape's SDF is surely positive (inf: plane)."""
        if self.kind == "plane":
            return math.inf
        if self.kind == "box":
            return float(np.linalg.norm(self.half_extents))
        if self.kind == "sphere":
            return float(self.radius)
        if self.kind == "capsule":
            return float(self.radius + self.half_length)
        if self.kind == "cylinder":
            return float(math.hypot(self.radius, self.half_length))
        raise ValueError("a mesh's bounding radius comes from its bake")

    @classmethod
    def from_arrays(cls, vertices: np.ndarray, faces: np.ndarray, name: Optional[str] = None,
                    **kwargs) -> "ShapeSpec":
        """A mesh shape from in-memory arrays (e.g. a coacd convex piece in its link frame): the
        arrays go to `cache_dir()/meshes/<content hash>.npz`, which the spec names, so the config
        stays a plain, saveable description."""
        from crosshand.core.paths import cache_dir

        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        digest = hashlib.sha256(v.tobytes() + b"|" + f.tobytes()).hexdigest()[:32]
        folder = cache_dir() / "meshes"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{digest}.npz"
        if not path.exists():
            from crosshand.core.atomic import atomic_path

            with atomic_path(path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, vertices=v, faces=f)
        return cls(kind="mesh", name=name, mesh=str(path), **kwargs)


def check_pose(p: np.ndarray, q: np.ndarray, where: str) -> np.ndarray:
    """Validate positions [..., 3] and quaternions [..., 4]; return the normalised quaternions."""
    if p.shape[-1:] != (3,) or q.shape[-1:] != (4,):
        raise ConfigError(f"{where}: a pose is position [3] and quaternion wxyz [4], got shapes "
                          f"{p.shape} and {q.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ConfigError(f"{where}: pose has a NaN or inf (position {np.asarray(p).reshape(-1, 3)[0].tolist()}..., "
                          f"quaternion {np.asarray(q).reshape(-1, 4)[0].tolist()}...)")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-6):
        raise ConfigError(f"{where}: quaternion has zero norm")
    return q / n


def load_mesh_arrays(spec: ShapeSpec, where: str) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices [N, 3] m, faces [M, 3], display name) of a mesh shape, scaled."""
    path = Path(spec.mesh).expanduser()
    if not path.is_absolute():
        from crosshand.robots.asset_paths import asset_path

        path = asset_path(path)
    if not path.exists():
        raise AssetError(f"{where}: mesh file missing: {path}")
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            if "vertices" not in z or "faces" not in z:
                raise AssetError(f"{where}: {path} must hold arrays `vertices` and `faces`")
            v, f = z["vertices"], z["faces"]
    else:
        import trimesh

        m = trimesh.load(path, force="mesh")
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
    return np.asarray(v, np.float64) * spec.mesh_scale, f, path.name
