"""Suggest primitive maps for a new robot hand from its kinematics (`crosshand hands suggest <uid>`).

Starts from `derive_primitive_specs` (finger semantics) and replaces the pinch targets by
solving small bounded least-squares problems with the hand's FK (torch, projected Adam):
    FingersPinch: index flexion + thumb joints that bring the two fingertips together,
    ThumbPinch:   thumb joints that bring the thumb tip to the index finger's second link,
and uses the ThumbPinch pose as the tucked thumb of Push. The result is a starting point for the
YAML, to be looked at (`crosshand hands show`), not a ground truth.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from crosshand.robots.description import PrimitiveSpec
from crosshand.robots.primitives import derive_primitive_specs

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand


def _minimise_distance(hand: "Hand", joints: list[str], q0: np.ndarray, link_a: str, link_b: str,
                       iters: int = 300, lr: float = 0.05) -> np.ndarray:
    import torch

    kin = hand.kinematics("cpu", "float64")
    ia, ib = hand.link_names.index(link_a), hand.link_names.index(link_b)
    cols = [hand.joint_names.index(j) for j in joints]
    lo, hi = torch.tensor(hand.lower[cols]), torch.tensor(hand.upper[cols])
    base = torch.tensor(q0)[None]
    x = torch.tensor(q0[cols], requires_grad=True)
    opt = torch.optim.Adam([x], lr=lr)
    for _ in range(iters):
        q = base.clone()
        q[0, cols] = x
        T = kin.link_poses(q)[0]
        loss = ((T[ia, :3, 3] - T[ib, :3, 3]) ** 2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            x.copy_(torch.maximum(torch.minimum(x, hi), lo))
    out = q0.copy()
    out[cols] = x.detach().numpy()
    return out


def _round_inside(value: float, lo: float, hi: float, digits: int = 4) -> float:
    """Round for a readable YAML map, then clip: rounding a value at a limit must not leave the range."""
    return float(min(max(round(float(value), digits), lo), hi))


def suggest_primitive_specs(hand: "Hand") -> dict[str, PrimitiveSpec]:
    d = hand.description
    lower = dict(zip(hand.joint_names, hand.lower))
    upper = dict(zip(hand.joint_names, hand.upper))

    def rnd(j: str, v: float) -> float:
        return _round_inside(v, lower[j], upper[j])
    specs = derive_primitive_specs(d.fingers, lower, upper)
    thumbs = [f for f in d.fingers.values() if f.is_thumb]
    others = [(n, f) for n, f in d.fingers.items() if not f.is_thumb]
    if not thumbs or not others:
        return specs
    thumb, (index_name, index) = thumbs[0], others[0]
    q0 = hand.rest_q.copy()
    flex = [j for j in index.joints if j not in index.spread_joints]
    pinch = _minimise_distance(hand, flex + thumb.joints, q0, thumb.tip_link, index.tip_link)
    specs["FingersPinch"].groups = {
        index_name: {j: rnd(j, pinch[hand.joint_names.index(j)]) for j in flex},
        "thumb": {j: rnd(j, pinch[hand.joint_names.index(j)]) for j in thumb.joints}}
    second = hand.urdf.joints[index.joints[min(1, len(index.joints) - 1)]].child
    tp = _minimise_distance(hand, thumb.joints, q0, thumb.tip_link, second)
    thumb_closed = {j: rnd(j, tp[hand.joint_names.index(j)]) for j in thumb.joints}
    specs["ThumbPinch"].groups = {"thumb": dict(thumb_closed)}
    if "Push" in specs:
        specs["Push"].start = dict(thumb_closed)
        specs["Push"].groups = {n: {j: rnd(j, v) for j, v in g.items()} for n, g in specs["Push"].groups.items()}
    return specs
