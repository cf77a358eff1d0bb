"""Planning targets: letters pressed into the dough, point clouds from files, box poses.

Letters (X, R, T, A) are strokes: polylines in the unit square in letter coordinates (right, up).
On the table the letter's up is world +x (where the hand's fingers point) and its right world -y,
so it reads upright seen from above with the fingers pointing away. The target is a slab of dough of
`size` x `size` x `height` on the table (z = 0) centred at `center`, with every point within
`stroke_width / 2` of a stroke and above `height - depth` removed: the letter pressed `depth` deep
into the top. `mode="raised"` keeps only the stroke region instead (a letter-shaped piece). Points
fill the volume (a lattice of `spacing`), then farthest point sampling picks `n_points`, like the
env's observed object particles (an FPS subset of the material's volume particles).

Files: `.npy` ([M, 3] float, metres) or `.ply` (a point cloud's vertices; a mesh's surface sampled).
Box targets: a planar pose (xy of the centre, yaw) with the box-frame reference points of the push
env's particles; `points()` are those points at the target pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError

# Strokes in the unit square, (x, y) with y up: each a polyline.
_BOWL = [(0.2, 1.0), (0.6, 1.0), (0.78, 0.93), (0.85, 0.78), (0.78, 0.62), (0.6, 0.55), (0.2, 0.55)]
LETTER_STROKES: dict[str, list[list[tuple[float, float]]]] = {
    "X": [[(0.1, 0.0), (0.9, 1.0)], [(0.1, 1.0), (0.9, 0.0)]],
    "T": [[(0.05, 1.0), (0.95, 1.0)], [(0.5, 1.0), (0.5, 0.0)]],
    "A": [[(0.1, 0.0), (0.5, 1.0)], [(0.5, 1.0), (0.9, 0.0)], [(0.27, 0.42), (0.73, 0.42)]],
    "R": [[(0.2, 0.0), (0.2, 1.0)], _BOWL, [(0.45, 0.55), (0.85, 0.0)]],
}


@dataclass
class PointCloudTarget:
    points: np.ndarray  # [M, 3] m, world frame
    name: str = ""


@dataclass
class BoxTarget:
    """A box pose: centre xy [m] and yaw [rad] about z; reference_points [No, 3] in the box frame."""

    position: Sequence[float]
    yaw: float
    reference_points: np.ndarray
    name: str = "box"

    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def points(self, z: Optional[float] = None) -> np.ndarray:
        """The reference points at the target pose (z: the box centre height; default keeps the
        reference's own z offset above the table, i.e. the centre at half the box height)."""
        ref = np.asarray(self.reference_points, np.float64)
        zc = (ref[:, 2].max() - ref[:, 2].min()) / 2 if z is None else z
        return ref @ self.rotation().T + np.array([self.position[0], self.position[1], zc])

    def centroid_xy(self) -> np.ndarray:
        """Where the centroid of the particles is at the target pose (BoxPoseCost compares to it)."""
        return (np.asarray(self.reference_points, np.float64).mean(0) @ self.rotation().T)[:2] + np.asarray(self.position[:2])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p [N, 2] to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def stroke_distance(letter: str, p: np.ndarray) -> np.ndarray:
    """Distance [unit-square units] of points p [N, 2] (unit square coordinates) to the letter's strokes."""
    if letter not in LETTER_STROKES:
        raise ConfigError(f"target letter {letter!r}: known letters {', '.join(LETTER_STROKES)}")
    d = np.full(len(p), np.inf)
    for line in LETTER_STROKES[letter]:
        pts = np.asarray(line, np.float64)
        for a, b in zip(pts[:-1], pts[1:]):
            d = np.minimum(d, _segment_distance(p, a, b))
    return d


def letter_target(letter: str, size: float = 0.05, height: float = 0.02, depth: float = 0.008,
                  stroke_width: float = 0.2, center: Sequence[float] = (0.0, 0.0), n_points: int = 300,
                  spacing: float = 0.0015, mode: str = "pressed", seed: int = 0) -> PointCloudTarget:
    """The letter pressed `depth` [m] into a slab of `size` x `size` x `height` [m] (module doc);
    stroke_width is a fraction of `size`."""
    if mode not in ("pressed", "raised"):
        raise ConfigError(f"letter target mode {mode!r}: choose pressed or raised")
    if not (size > 0 and height > 0 and 0 <= depth <= height and spacing > 0 and 0 < stroke_width < 1):
        raise ConfigError("letter target: size, height, spacing > 0, 0 <= depth <= height, 0 < stroke_width < 1 needed")
    n = [max(2, int(round(size / spacing))), max(2, int(round(size / spacing))), max(2, int(round(height / spacing)))]
    axes = [(np.arange(k) + 0.5) / k for k in n]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)  # unit cube, cell centres
    # letter coordinates (lx right, ly up) on the slab: up = world +x, right = world -y
    lx, ly = 1.0 - g[:, 1], g[:, 0]
    on_stroke = stroke_distance(letter, np.stack([lx, ly], 1)) <= stroke_width / 2
    z = g[:, 2] * height
    keep = ~(on_stroke & (z > height - depth)) if mode == "pressed" else on_stroke
    pts = np.stack([(g[:, 0] - 0.5) * size + center[0], (g[:, 1] - 0.5) * size + center[1], z], 1)[keep]
    return PointCloudTarget(_fps(pts, n_points, seed), name=f"letter {letter} ({mode})")


def _fps(pts: np.ndarray, n: int, seed: int) -> np.ndarray:
    import fpsample

    if len(pts) < n:
        raise ConfigError(f"target: {len(pts)} points, fewer than n_points = {n}; use a finer spacing")
    start = int(np.random.default_rng(seed).integers(len(pts)))
    return np.asarray(pts[np.sort(fpsample.fps_sampling(pts, n, start_idx=start))], np.float64)


def load_point_cloud(path: str | Path, n_points: Optional[int] = None, seed: int = 0) -> PointCloudTarget:
    """[M, 3] points [m] from .npy or .ply (FPS down to n_points when given and fewer than M)."""
    p = Path(path)
    if not p.is_file():
        raise SchemaError(f"target file not found: {p}")
    if p.suffix.lower() == ".npy":
        try:
            pts = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise SchemaError(f"{p}: not a readable .npy array ({e})") from None
    elif p.suffix.lower() == ".ply":
        import trimesh

        try:
            geom = trimesh.load(p, process=False)
        except Exception as e:  # trimesh raises many kinds on a bad file
            raise SchemaError(f"{p}: not a readable PLY ({type(e).__name__}: {e})") from None
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            pts, _ = trimesh.sample.sample_surface(geom, max(n_points or 0, 4096) * 4, seed=seed)
        else:
            pts = np.asarray(getattr(geom, "vertices", []))
    else:
        raise SchemaError(f"{p}: target files are .npy or .ply, got {p.suffix or 'no suffix'}")
    pts = np.asarray(pts, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise SchemaError(f"{p}: a target point cloud must be a finite [M, 3] array, got shape {pts.shape}")
    if n_points and len(pts) > n_points:
        pts = _fps(pts, n_points, seed)
    return PointCloudTarget(pts, name=p.name)


@dataclass
class TargetConfig:
    """What to reach: kind letter | file | box."""

    kind: str = "letter"
    letter: str = "X"
    size: float = 0.05          # m: letter slab edge
    height: float = 0.02        # m: letter slab height
    depth: float = 0.008        # m: how deep the strokes are pressed
    stroke_width: float = 0.2   # fraction of size
    mode: str = "pressed"       # pressed | raised
    path: str = ""              # kind file: .npy / .ply
    center: list[float] = field(default_factory=lambda: [0.0, 0.0])  # m, xy on the table (letters)
    position: list[float] = field(default_factory=lambda: [0.05, 0.0])  # m, box centre xy (kind box)
    yaw: float = 0.3            # rad (kind box)
    n_points: int = 300
    seed: int = 0


def make_target(cfg: TargetConfig, box_reference: Optional[np.ndarray] = None):
    if cfg.kind == "letter":
        return letter_target(cfg.letter, cfg.size, cfg.height, cfg.depth, cfg.stroke_width, cfg.center,
                             cfg.n_points, mode=cfg.mode, seed=cfg.seed)
    if cfg.kind == "file":
        return load_point_cloud(cfg.path, cfg.n_points, cfg.seed)
    if cfg.kind == "box":
        if box_reference is None:
            raise ConfigError("a box target needs the box-frame reference points (the push env's box_points)")
        return BoxTarget(cfg.position, cfg.yaw, np.asarray(box_reference, np.float64))
    raise ConfigError(f"target.kind {cfg.kind!r}: choose letter, file or box")
