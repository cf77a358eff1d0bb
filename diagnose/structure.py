"""Is a residual field structured, or noise? The coherent part of a residual and a sign-flip test.

A missing effect leaves a residual that is smooth over the surface (a field that neighbouring points
share); sensor noise does not. So the magnitude alone (RMS over the noise floor) cannot tell the
two apart: white noise of a badly estimated floor reaches any RMS, and an effect that moves the
whole object alike (swelling, a tilt) raises every region and phase together, so no cell stands
out of the others either.

The statistic: per frame, every point's residual r_i times the mean of its neighbours' residuals
(within `radius_spacings` x the cloud's mean nearest-neighbour spacing, the point itself excluded),
    S = sum_i r_i m_i,   m_i = (1 / deg_i) sum_{j in N(i)} r_j.
For r = s + n, a field s that varies little over a neighbourhood plus independent zero-mean noise
n of any variance, E[S] = sum_i s_i m(s)_i ~ sum_i s_i^2: the noise drops out (E[n_i n_j] = 0 for
i != j), so S / M (M points with a neighbour) estimates the mean square of the coherent part alone,
exactly c^2 for a constant offset c whatever the noise.

Its test against "independent noise symmetric about zero" (which holds whatever the noise's
distribution or variance per point): under that hypothesis flipping the residuals' signs
independently leaves their joint distribution unchanged, so conditional on |r| the sign-flipped S
has mean 0 and, written over unordered neighbour pairs (a, b) with weight w_ab = 1/deg_a + 1/deg_b
(S = sum_pairs w_ab r_a r_b), variance
    V = sum_pairs w_ab^2 r_a^2 r_b^2
(distinct pairs are uncorrelated under independent flips). z = S / sqrt(V), frames pooled (their
S and V add). A significant z alone is not "structured": the fill of the first frame, a settling
that the model does not hold or a sensor whose noise is not white leave a small coherent part
too, with many thousand points significant; what counts is how large it is (in noise floors
squared) and how far it rises over what the replay leaves before the hand acts.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class Coherence:
    """Pooled over frames: S, its sign-flip variance V, the points with a neighbour M and the sum of
    squared residuals Q (all in the residual's units squared)."""
    S: float = 0.0
    V: float = 0.0
    M: int = 0
    Q: float = 0.0

    def add(self, other: "Coherence") -> "Coherence":
        return Coherence(self.S + other.S, self.V + other.V, self.M + other.M, self.Q + other.Q)

    @property
    def coherent_ms(self) -> float:
        """Mean square of the coherent (neighbour-shared) part: S / M."""
        return self.S / self.M if self.M else 0.0

    @property
    def total_ms(self) -> float:
        return self.Q / self.M if self.M else 0.0

    @property
    def z(self) -> float:
        """S in standard deviations of its sign-flip distribution (0 where nothing was measured)."""
        return float(self.S / np.sqrt(self.V)) if self.V > 0 else 0.0

    def to_json(self) -> dict[str, float]:
        return {"coherent_ms": self.coherent_ms, "white_ms": self.total_ms - self.coherent_ms,
                "total_ms": self.total_ms, "z": self.z, "points": self.M}


def neighbour_pairs(points: np.ndarray, radius_spacings: float = 2.5) -> np.ndarray:
    """Unordered neighbour pairs [P, 2] within `radius_spacings` x the mean nearest-neighbour spacing."""
    if len(points) < 2:
        return np.zeros((0, 2), int)
    tree = cKDTree(points)
    d, _ = tree.query(points, k=2)
    return tree.query_pairs(radius_spacings * float(np.mean(d[:, 1])), output_type="ndarray")


def frame_coherence(points: np.ndarray, residual: np.ndarray, radius_spacings: float = 2.5) -> Coherence:
    """The coherent-part statistic of one frame (module docstring)."""
    r = np.asarray(residual, float)
    pairs = neighbour_pairs(np.asarray(points, float), radius_spacings)
    if not len(pairs):
        return Coherence()
    a, b = pairs[:, 0], pairs[:, 1]
    deg = np.bincount(np.concatenate([a, b]), minlength=len(r)).astype(float)
    w = 1.0 / deg[a] + 1.0 / deg[b]
    S = float(np.sum(w * r[a] * r[b]))
    V = float(np.sum(w ** 2 * r[a] ** 2 * r[b] ** 2))
    has = deg > 0
    return Coherence(S, V, int(has.sum()), float(np.sum(r[has] ** 2)))


def pooled(parts: Iterable[Coherence]) -> Coherence:
    out = Coherence()
    for p in parts:
        out = out.add(p)
    return out
