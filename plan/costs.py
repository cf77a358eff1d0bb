"""Planning costs: predicted object particles [S, No, 3] vs a target -> one value per sample [S].

    Cost protocol:     cost(pred [S, No, 3] torch, target) -> [S] torch   (lower is better)
    Penalty protocol:  penalty(motion: HandMotion) -> [S] torch           (added to the cost)

* ChamferCost: symmetric Chamfer distance (mean nearest-neighbour distance both ways, metres),
  `crosshand.learn.losses.chamfer`, in chunks of samples to bound the [S, No, M] distance block.
* SinkhornEMDCost: entropic optimal transport between the uniform measures on the two sets with
  cost |x - y| (geomloss SamplesLoss("sinkhorn", p=1)), the debiased Sinkhorn divergence, without
  gradients; it tends to the exact EMD (mean matched distance) as blur -> 0 and ranks candidates
  like it, but reads low at a finite blur (measured: 8 % under the exact EMD of two 120-point
  clouds at blur 0.5 mm, 30 % at 2 mm). Planning only: `exact_emd` (Hungarian assignment, scipy) is
  the evaluation metric. Cost on a 2-core CPU under load: ~8 s per 64 samples of 300 points, ~10x
  a Chamfer evaluation, so CPU presets plan on Chamfer.
* BoxPoseCost: the box's planar pose fitted to its particles (centroid, and yaw by 2-D Procrustes
  against the box-frame reference points: yaw = atan2(sum cross(r_i, p_i), sum r_i . p_i) over
  centred xy), then |c - c*| + yaw_weight * |wrap(yaw - yaw*)|, metres + metres per radian.
* TablePenalty: weight * the deepest hand particle below the table plane (+ margin) over the whole
  motion, max_t,i relu(z0 + margin - z_ti) [m]: commanded hands may not dig into the table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import torch

from crosshand.core.errors import ConfigError

if TYPE_CHECKING:
    from crosshand.plan.motion import HandMotion


@runtime_checkable
class Cost(Protocol):
    def __call__(self, pred: torch.Tensor, target: Any) -> torch.Tensor: ...


@runtime_checkable
class Penalty(Protocol):
    def __call__(self, motion: "HandMotion") -> torch.Tensor: ...


def _target_points(target: Any, like: torch.Tensor) -> torch.Tensor:
    pts = getattr(target, "points", target)
    t = torch.as_tensor(np.asarray(pts) if not isinstance(pts, torch.Tensor) else pts, dtype=like.dtype,
                        device=like.device)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ConfigError(f"a point-cloud target must be [M, 3], got {tuple(t.shape)}")
    return t


@dataclass
class ChamferCost:
    chunk: int = 64  # samples per distance block

    def __call__(self, pred: torch.Tensor, target: Any) -> torch.Tensor:
        from crosshand.learn.losses import chamfer

        y = _target_points(target, pred)
        return torch.cat([chamfer(pred[i:i + self.chunk], y.expand(len(pred[i:i + self.chunk]), -1, -1))
                          for i in range(0, len(pred), self.chunk)])


@dataclass
class SinkhornEMDCost:
    blur: float = 0.002     # m: the entropic length scale (geomloss blur); smaller is closer to EMD, slower
    scaling: float = 0.5    # epsilon annealing ratio per Sinkhorn iteration (geomloss); nearer 1 is slower
    chunk: int = 64

    def __post_init__(self) -> None:
        from geomloss import SamplesLoss

        self._loss = SamplesLoss("sinkhorn", p=1, blur=self.blur, scaling=self.scaling, debias=True,
                                 backend="tensorized")

    @torch.no_grad()
    def __call__(self, pred: torch.Tensor, target: Any) -> torch.Tensor:
        y = _target_points(target, pred)
        out = []
        for i in range(0, len(pred), self.chunk):
            x = pred[i:i + self.chunk].contiguous()
            out.append(self._loss(x, y.expand(len(x), -1, -1).contiguous()))
        return torch.cat(out)


def exact_emd(pred: np.ndarray, target: np.ndarray) -> float:
    """Evaluation EMD [m]: mean matched distance of the optimal assignment (Hungarian, scipy)."""
    from crosshand.learn.losses import emd_exact

    return emd_exact(np.asarray(pred, np.float64), np.asarray(getattr(target, "points", target), np.float64))


def chamfer_np(pred: np.ndarray, target: np.ndarray) -> float:
    """Evaluation Chamfer distance [m] of two point sets (exact nearest neighbours, scipy)."""
    from scipy.spatial import cKDTree

    x = np.asarray(pred, np.float64)
    y = np.asarray(getattr(target, "points", target), np.float64)
    return float(cKDTree(y).query(x)[0].mean() + cKDTree(x).query(y)[0].mean())


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def fit_planar_pose(points: torch.Tensor, reference: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Planar pose of a rigid body from corresponding points: points [S, No, 3] world, reference
    [No, 3] in the body frame (centred there or not) -> (centroid xy [S, 2], yaw [S])."""
    c = points[..., :2].mean(1)                                  # [S, 2]
    p = points[..., :2] - c[:, None]                             # [S, No, 2]
    r = (reference[:, :2] - reference[:, :2].mean(0))[None]      # [1, No, 2]
    cross = (r[..., 0] * p[..., 1] - r[..., 1] * p[..., 0]).sum(1)
    dot = (r * p).sum((1, 2))
    # the body-frame centroid offset rotates with the body: centroid of the points = pose + R r_mean
    return c, torch.atan2(cross, dot)


@dataclass
class BoxPoseCost:
    yaw_weight: float = 0.05  # m per rad: 0.05 makes 1 rad cost as much as 5 cm

    def __call__(self, pred: torch.Tensor, target: Any) -> torch.Tensor:
        ref = torch.as_tensor(np.asarray(target.reference_points), dtype=pred.dtype, device=pred.device)
        if ref.shape != pred.shape[1:]:
            raise ConfigError(f"box target: {tuple(ref.shape)} reference points for {tuple(pred.shape[1:])} predicted")
        c, yaw = fit_planar_pose(pred, ref)
        goal = torch.as_tensor(np.asarray(target.centroid_xy(), np.float64), dtype=pred.dtype, device=pred.device)
        return (c - goal).norm(dim=1) + self.yaw_weight * wrap_angle(yaw - float(target.yaw)).abs()


@dataclass
class TablePenalty:
    weight: float = 10.0    # cost per metre below the plane
    table_z: float = 0.0    # m
    margin: float = 0.0     # m: penalise from this height above the table

    def __call__(self, motion: "HandMotion") -> torch.Tensor:
        z = motion.hand_particles[..., 2]                         # [S, N + 1, Ne]
        depth = (self.table_z + self.margin - z).clamp(min=0.0)
        return self.weight * depth.flatten(1).max(1).values
