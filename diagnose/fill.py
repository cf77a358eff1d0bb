"""The measured object filled with particles: the lattice the cloud was seen of.

The cameras see the top and the sides of the object, never its bottom. The fill is a lattice of
columns of particles standing on the table (or hanging below the lowest point seen, for a lifted
object):

1. **Footprint**: the lattice columns whose centres lie inside the convex hull of the points'
   footprint, shrunk by the surface offset less half a spacing.
2. **Heights**: each column runs from the table up to the layer nearest below the top seen over
   it, less the surface offset (`_layer_counts`: the points within 0.8 spacings of the column).
3. **Phase**: the horizontal sub-spacing shift that minimises the robust residual of the points
   against the lattice's surface (the union of balls of radius `offset` about the particles, as
   the residuals measure it), searched coarse (a tenth of a spacing) then fine (a fiftieth); then
   the footprint and the heights once more at that phase, and the fine search again.

`evidence` (the pooled static frames of an episode: the object at rest, three times the points of
one frame) is what steps 1-3 judge; `points` (the frame itself) decides only whether the object
rests on the table.

Why (measured on the benchmark's floor-friction dataset, 8 settled doughs of 196-320 particles,
0.8 mm depth noise, the true lattices known): the previous rule (one frame, a neighbourhood of two
cloud spacings, the phase by the median |residual| on a 0.5 mm grid) left the phase 0.2-0.5 mm off
and lost the top particle of 1-3 edge columns per dough. Replayed with the true parameters, that
fill left a loss of 6.93 floor^2 over the 8 episodes where the true initial state leaves 5.30, and
the floor friction minimising the loss was ~0.62 for a true 0.558 (either error alone moved it to
~0.58): the bias every replay shared. This fill: the phase within 0.13 mm, 6 of 8 doughs exact and
two one particle short; loss 5.36, the minimum at ~0.565.

The phase's residual is Huber's with its threshold at a quarter spacing (1.25 mm at 5 mm
particles: beyond a depth camera's noise, below the 4-5 mm a missing or extra particle leaves), so
an outlier pulls linearly.
"""
from __future__ import annotations

import numpy as np

from crosshand.core.errors import ConfigError

COARSE_STEP = 0.1      # phase search: steps of this share of a spacing, +-0.4 spacing
FINE_STEP = 0.02       # then +-2 of these around the best coarse step
CELL_RADIUS = 0.8      # a column's top from the points within this many spacings of its centre ...
MIN_CELL_POINTS = 3    # ... if at least this many, else from
NEIGHBOURHOOD = 2.0    # ... this many cloud spacings (the cloud's mean point distance)
TOP_BAND = 0.5         # the top: the median of the points within this many spacings below the
                       # second highest


def fit_loss(points: np.ndarray, particles: np.ndarray, spacing: float, offset: float) -> float:
    """Mean Huber loss (threshold a quarter spacing) of the points' signed distances to the surface
    of the particles [m^2]."""
    from crosshand.diagnose.residuals import huber_residual, signed_distance

    d = signed_distance(points, particles, spacing, offset)
    return float(np.mean(huber_residual(d, 0.25 * spacing) ** 2))


class _Columns:
    """A lattice as columns: centres [C, 2], layer counts [C], a common bottom layer and phase."""

    def __init__(self, xy: np.ndarray, n: np.ndarray, bottom: float, spacing: float):
        self.xy, self.n, self.bottom, self.spacing = xy, n.astype(int), float(bottom), float(spacing)
        self.shift = np.zeros(2)

    def particles(self, n: np.ndarray | None = None) -> np.ndarray:
        n = self.n if n is None else n
        s = self.spacing
        out = [np.column_stack([np.repeat((c + self.shift)[None], k, 0), self.bottom + s / 2 + s * np.arange(k)])
               for c, k in zip(self.xy, n) if k > 0]
        return np.concatenate(out) if out else np.zeros((0, 3))


def _footprint(pts: np.ndarray, spacing: float, off: float, phase: np.ndarray | None = None) -> np.ndarray:
    """Centres [C, 2] of the lattice columns inside the cloud's footprint: a lattice starting
    `off` inside the cloud's extent, or through the point `phase` [2]."""
    from scipy.spatial import ConvexHull

    xy = pts[:, :2]
    hull = ConvexHull(xy)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    start = lo + off if phase is None else phase + spacing * np.floor((lo - phase) / spacing)
    gx = np.arange(start[0], hi[0] + 1e-9, spacing)
    gy = np.arange(start[1], hi[1] + 1e-9, spacing)
    cols = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    # a column belongs to the body when its centre lies more than off - spacing / 2 inside the
    # outline: the outermost true column lies `off` inside it, the next one out `off - spacing`, so
    # the midpoint separates them with the most room for what moves the outline: the rounded
    # corners of a body of balls (the hull's chords cut a corner ball up to (1 - 1/sqrt 2) off
    # inside) and sub-mm noise
    inside = np.all(cols @ hull.equations[:, :2].T + hull.equations[:, 2] <= -off + 0.5 * spacing, axis=1)
    return cols[inside]


def _neighbourhood(points: np.ndarray, spacing: float) -> float:
    """NEIGHBOURHOOD cloud spacings (the mean distance of the points over their footprint's
    bounding box), at least one lattice spacing [m]."""
    area = max(float(np.ptp(points[:, 0]) * np.ptp(points[:, 1])), spacing * spacing)
    return max(NEIGHBOURHOOD * float(np.sqrt(area / len(points))), spacing)


def _layer_counts(xy: np.ndarray, evidence: np.ndarray, spacing: float, off: float, bottom: float,
                  raise_top: float) -> np.ndarray:
    """Layers [C] of the columns at xy [C, 2] (0: nothing seen over it): up to the layer nearest
    below the top seen over the column less the offset, plus `raise_top`.

    The top seen over a column: of its points within CELL_RADIUS spacings horizontally (at least
    MIN_CELL_POINTS of them, else of the wider NEIGHBOURHOOD's), the median of those in the band
    within TOP_BAND spacings below the second highest (one outlier does not set it). Why (measured
    on the benchmark's settled doughs): a wider neighbourhood and a band of a whole spacing below a
    95th percentile took in the rounded edge and the sides of an edge column and set the top of
    1-3 edge columns per dough 2-3.5 mm low, a layer lost. Over a column of balls of radius r the
    top points within 0.8 spacings lie in the 1.7 mm below the top ball's crest (r - sqrt(r^2 -
    (0.8 s)^2) at 5 mm spacing and r = 4.5 mm); the side points that still reach into the cell
    (the lower balls' flanks) lie more than a spacing lower: half a spacing below the second
    highest point keeps the first and drops the second, with room for depth noise.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(evidence[:, :2])
    wide = _neighbourhood(evidence, spacing)
    near = tree.query_ball_point(xy, CELL_RADIUS * spacing)
    far = tree.query_ball_point(xy, wide)
    out = np.zeros(len(xy), int)
    for i, (nb_c, nb_w) in enumerate(zip(near, far)):
        if len(nb_c) >= MIN_CELL_POINTS:
            z = np.sort(evidence[nb_c, 2])
            top = float(np.median(z[z >= z[-2] - TOP_BAND * spacing]))
        elif nb_w:
            z = evidence[nb_w, 2]
            z_ref = np.percentile(z, 95)
            top = float(np.median(z[z >= z_ref - spacing]))
        else:
            continue
        top += raise_top - off
        # the layer whose centre lies nearest below the surface seen, less the offset: rounded,
        # not floored, so that noise on the top surface does not drop a whole layer
        out[i] = max(int(np.floor((top - bottom - spacing / 2) / spacing + 0.5)) + 1, 0)
    return out


def _align(col: _Columns, evidence: np.ndarray, spacing: float, offset: float, drop: np.ndarray,
           centre: np.ndarray, step: float, half_steps: int) -> None:
    """Set col.shift to the shift (a grid of `step` spacings, +-half_steps about `centre`) that
    minimises the fit loss."""
    best, best_shift = np.inf, col.shift
    offs = np.arange(-half_steps, half_steps + 1) * step * spacing
    for dx in offs:
        for dy in offs:
            col.shift = centre + np.array([dx, dy])
            score = fit_loss(evidence, col.particles() - drop, spacing, offset)
            if score < best - 1e-18:
                best, best_shift = score, col.shift.copy()
    col.shift = best_shift


def fill_cloud(points: np.ndarray, spacing: float, floor_z: float = 0.0, floor_margin: float | None = None,
               offset: float | None = None, align: bool = True, settle_drop: float = 0.0,
               evidence: np.ndarray | None = None) -> np.ndarray:
    """Particles [n, 3] on a lattice of `spacing` filling the measured shape (points [m, 3]).

    Columns stand on the floor if the cloud comes within `floor_margin` (default two spacings) of
    it (the object rests there; its bottom is never seen), else below the cloud's lowest point (a
    lifted object). `offset`: the surface lies that far beyond the outermost particles (default
    half a spacing). `settle_drop`: the lattice is cut as it was before it settled (a model that
    settles its fill first sinks it by that much again): its top is raised by it, and the surface
    compared with the points is the lattice lowered by it. `align`: choose the horizontal phase
    (module doc); `evidence`: the points the footprint, heights and phase are judged on (default
    `points`). Exact for boxes on the table; an object with overhangs or a concave footprint is
    filled too fully."""
    pts = np.asarray(points, np.float64)
    off = 0.5 * spacing if offset is None else float(offset)
    if len(pts) < 8:
        raise ConfigError(f"fill: {len(pts)} measured points; at least 8 are needed to fill a shape")
    margin = 2.0 * spacing if floor_margin is None else floor_margin
    ev = pts if evidence is None else np.asarray(evidence, np.float64)
    on_floor = bool(pts[:, 2].min() < floor_z + margin)
    bottom = floor_z if on_floor else pts[:, 2].min() + off - spacing / 2
    raise_top = settle_drop if on_floor else 0.0
    # the footprint from the points judged: the static frames' hull is the better sampled (on a
    # synthetic dough one frame's 200 points cut a corner column 1.7 mm inside, where the rule
    # needs 2 mm)
    xy = _footprint(ev, spacing, off)
    col = _Columns(xy, _layer_counts(xy, ev, spacing, off, bottom, raise_top), bottom, spacing)
    if not col.n.any():
        raise ConfigError("fill: no lattice column inside the measured footprint (spacing too coarse?)")
    if align:
        # the surface compared with the points: the lattice as it lies once settled
        drop = np.array([0.0, 0.0, raise_top])
        _align(col, ev, spacing, off, drop, np.zeros(2), COARSE_STEP, 4)
        _align(col, ev, spacing, off, drop, col.shift.copy(), FINE_STEP, 2)
        # the footprint and heights again at the aligned phase (a first lattice half a spacing
        # out of phase leaves an edge column out, and the columns' cells have moved), then the
        # phase once more
        xy = _footprint(ev, spacing, off, phase=col.xy[0] + col.shift)
        n = _layer_counts(xy, ev, spacing, off, bottom, raise_top)
        if n.any():
            col = _Columns(xy, n, bottom, spacing)
            _align(col, ev, spacing, off, drop, np.zeros(2), FINE_STEP, 2)
    return col.particles()
