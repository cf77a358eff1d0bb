"""Motion primitives: low-dimensional parameter vectors -> joint and wrist trajectories of T steps.

The paper's action spaces (Sec. III): for plasticine, FingersPinch (rotation about z + index
finger and thumb closing towards each other), PalmPress (rotation about z + translation along z),
ThumbPinch (rotation about z + the thumb's own DoFs); for box pushing, Push (planar wrist
translation + the number of fingers that make contact). Sampling the parameters uniformly inside
their bounds gives the random interaction data.

Parameters (names fixed, bounds per hand in the description's `primitives` map):
    FingersPinch (yaw, close, dz)   ThumbPinch (yaw, close, dz)   PalmPress (yaw, dz)   Push (dx, dy, n_fingers)
The pinches' dz (<= 0) is a descent: the wrist lowers by |dz| while it turns (the approach phase),
so the fingers close around the dough instead of above it. Without it every pinch closed at the
reset height, the lowest hand particle 1 cm over the dough: many closed in the air, and LEAP's
and Shadow-without-forearm's ThumbPinch never reached the dough (bench/plan.py reach).
Push's dx is forward only (towards the object the push env places in front of the hand, +x) and
dy within +-3 cm (the paper-scale box is 6 cm wide): the earlier +-5 cm in both sent half of the
random pushes away from the box and many past it, so most episodes never touched it (measured
with the tiny push preset, 8 episodes per hand: 1-3 of 8 before, see the generate summary).
Timing with phase s = t / (T - 1) and r = rotate_fraction:
    a(s) = min(1, s / r)                    approach: wrist yaw and the pinches' descent (Push: curling of the idle fingers)
    b(s) = clip((s - r) / (1 - r), 0, 1)    finger closing / pressing / pushing progress
    q(s) = q0 + b(s) * close * (q_closed - q0) on the primitive's groups, q0 elsewhere
    W(s) = Trans(p0 + a(s) * descent + b(s) * dp + (I - Rz(a(s) yaw)) R0 c) @ Rz(a(s) * yaw) @ R0
The yaw turns the hand about the vertical line through its pivot c (wrist frame; W0 = (R0, p0)),
not about the wrist: `yaw_pivot` in the description, by default the centre of the palm's and
fingers' particles in the start pose. Turning about the flange swung the fingers of hands whose
flange sits far behind them (Shadow's forearm, the human wrist) off a 3-6 cm dough: with the
pivot at the wrist, 55-62 % of their random pinches reached it.
Every joint value is a convex combination of q0 and a closed value, both checked against the
hand's effective limits when the primitive is built, so trajectories never leave the limits.

For generated hands (human, procedural) `derive_primitive_specs` builds the maps from the finger
semantics alone (thumb vs fingers, spread joints, flexion = positive direction).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.core.registry import unknown_key_message

from crosshand.robots.description import PRIMITIVE_PARAMS, Finger, PrimitiveSpec

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand


@dataclass
class Trajectory:
    q: np.ndarray  # [..., T, dof] joint targets (rad / m)
    wrist: np.ndarray  # [..., T, 4, 4] wrist poses in the world frame


def _rz(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(np.shape(angle) + (4, 4))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = R[..., 3, 3] = 1.0
    return R


class Primitive:
    def __init__(self, hand: "Hand", name: str, spec: PrimitiveSpec):
        self.hand, self.name, self.spec = hand, name, spec
        self.param_names = PRIMITIVE_PARAMS[name]
        self.low = np.array([spec.bounds[p][0] for p in self.param_names], dtype=np.float64)
        self.high = np.array([spec.bounds[p][1] for p in self.param_names], dtype=np.float64)
        idx = {j: i for i, j in enumerate(hand.joint_names)}
        where = f"hand {hand.uid}: primitives.{name}"

        def in_limits(j: str, v: float, key: str) -> float:
            i = idx[j]
            if not hand.lower[i] - 1e-9 <= v <= hand.upper[i] + 1e-9:
                raise ConfigError(f"{where}.{key}.{j} = {v} is outside the joint's limits "
                                  f"[{hand.lower[i]:.4f}, {hand.upper[i]:.4f}]")
            return float(np.clip(v, hand.lower[i], hand.upper[i]))

        self._pivot: Optional[np.ndarray] = None
        self.q0 = hand.rest_q.copy()
        for j, v in spec.start.items():
            self.q0[idx[j]] = in_limits(j, v, "start")
        # One row per group: closed - q0 on the group's joints, 0 elsewhere. [G, dof]
        self.group_names = list(spec.groups)
        self.group_delta = np.zeros((len(spec.groups), hand.dof))
        for g, (gname, joints) in enumerate(spec.groups.items()):
            for j, v in joints.items():
                self.group_delta[g, idx[j]] = in_limits(j, v, f"groups.{gname}") - self.q0[idx[j]]
        if name == "Push" and len(self.group_names) == 0:
            raise ConfigError(f"{where}: Push needs one group per finger (the fingers that can curl away)")

    @property
    def pivot(self) -> np.ndarray:
        """[3] the yaw pivot c in the wrist frame (module doc), computed once."""
        if self._pivot is None:
            if self.spec.yaw_pivot is not None:
                self._pivot = np.array(list(self.spec.yaw_pivot) + [0.0] * (3 - len(self.spec.yaw_pivot)), np.float64)
            else:
                self._pivot = working_centre(self.hand, self.q0)
        return self._pivot

    @property
    def dim(self) -> int:
        return len(self.param_names)

    def sample(self, n: int, rng: Optional[np.random.Generator] = None) -> np.ndarray:
        """n parameter vectors uniform inside the bounds: [n, P] (Push: integer n_fingers)."""
        rng = rng if rng is not None else np.random.default_rng()
        p = rng.uniform(self.low, self.high, size=(n, self.dim))
        if self.name == "Push":
            k = self.param_names.index("n_fingers")
            p[:, k] = rng.integers(int(np.ceil(self.low[k])), int(np.floor(self.high[k])) + 1, size=n)
        return p

    def clip(self, params: np.ndarray) -> np.ndarray:
        return np.clip(params, self.low, self.high)

    def trajectory(self, params: np.ndarray, steps: int, start_wrist: Optional[np.ndarray] = None) -> Trajectory:
        """params [P] or [N, P] -> Trajectory with q [(N,) T, dof] and wrist [(N,) T, 4, 4]."""
        params = np.asarray(params, dtype=np.float64)
        single = params.ndim == 1
        P = self.clip(np.atleast_2d(params))  # [N, P]
        if P.shape[1] != self.dim:
            raise ValueError(f"{self.name} takes {self.dim} parameters {self.param_names}, got {P.shape[1]}")
        if steps < 2:
            raise ValueError("a trajectory needs at least 2 steps")
        W0 = np.eye(4) if start_wrist is None else np.asarray(start_wrist, dtype=np.float64)
        if W0.shape[-1] == 7:
            from crosshand.core.frames import pose_to_matrix

            W0 = pose_to_matrix(W0[..., :3], W0[..., 3:])
        if W0.shape not in ((4, 4), (len(P), 4, 4)):
            raise ValueError(f"start_wrist must be [4, 4], [7] or one per parameter row [{len(P)}, 4, 4], got {W0.shape}")
        W0 = np.broadcast_to(W0, (len(P), 4, 4))  # [N, 4, 4]
        s = np.linspace(0.0, 1.0, steps)
        r = self.spec.rotate_fraction
        a = np.minimum(1.0, s / r) if r > 0 else np.ones_like(s)  # [T]
        b = np.clip((s - r) / (1.0 - r), 0.0, 1.0)  # [T]
        get = {n: P[:, i] for i, n in enumerate(self.param_names)}  # each [N]
        N = len(P)
        yaw = get.get("yaw", np.zeros(N))
        dp = np.zeros((N, 3))
        descent = np.zeros((N, 3))  # moved with a(s): the approach
        amount = np.zeros((N, len(self.group_names)))  # closing amount per group, [N, G]
        progress = b  # which phase moves the groups
        if self.name in ("FingersPinch", "ThumbPinch"):
            amount[:] = get["close"][:, None]
            descent[:, 2] = get["dz"]
        elif self.name == "PalmPress":
            dp[:, 2] = get["dz"]
        elif self.name == "Push":
            dp[:, 0], dp[:, 1] = get["dx"], get["dy"]
            n_contact = np.rint(get["n_fingers"]).astype(int)
            amount = (np.arange(len(self.group_names))[None, :] >= n_contact[:, None]).astype(float)
            progress = a  # idle fingers curl first, then the wrist pushes
        q = self.q0 + progress[None, :, None] * (amount @ self.group_delta)[:, None, :]  # [N, T, dof]
        q = np.clip(q, self.hand.lower, self.hand.upper)  # round-off only: values are convex combinations
        R = _rz(a[None, :] * yaw[:, None])  # [N, T, 4, 4]
        R0 = np.zeros((N, 1, 4, 4))
        R0[:, 0, :3, :3], R0[:, 0, 3, 3] = W0[:, :3, :3], 1.0
        W = R @ R0
        # the pivot's offset from the wrist in world axes [N, 3] (no yaw, no swing: Push skips the FK)
        c = W0[:, :3, :3] @ self.pivot if np.any(yaw != 0) else np.zeros((N, 3))
        swing = c[:, None, :] - np.einsum("ntij,nj->nti", R[..., :3, :3], c)  # (I - Rz) R0 c, [N, T, 3]
        W[..., :3, 3] = (W0[:, None, :3, 3] + a[None, :, None] * descent[:, None, :] + b[None, :, None] * dp[:, None, :]
                         + swing)
        return Trajectory(q[0], W[0]) if single else Trajectory(q, W)


def working_links(hand: "Hand") -> list[str]:
    """The palm and the fingers: the parent link of each finger's first joint and every link below
    it (all links of a hand without finger semantics)."""
    urdf, fingers = hand.urdf, hand.description.fingers
    palms = {urdf.joints[f.joints[0]].parent for f in fingers.values() if f.joints}
    if not palms:
        return list(hand.link_names)

    def below_a_palm(link: str) -> bool:
        while link not in palms:
            j = urdf.parent_joint(link)
            if j is None:
                return False
            link = j.parent
        return True

    return [n for n in hand.link_names if below_a_palm(n)]


def working_centre(hand: "Hand", q: np.ndarray) -> np.ndarray:
    """[3] centre of the bounding box of the palm's and fingers' particles at joints q, identity
    wrist (so: in the wrist frame)."""
    import torch

    kin = hand.kinematics("cpu", "float64")
    with torch.no_grad():
        X = kin.particles(torch.as_tensor(np.asarray(q, np.float64)[None]))[0].numpy()
    keep = np.isin(np.asarray(hand.link_names)[hand.particles().link_ids], working_links(hand))
    X = X[keep] if keep.any() else X
    return (X.min(0) + X.max(0)) / 2


def build_primitives(hand: "Hand") -> dict[str, Primitive]:
    """The description's maps; a description without any (generated hands) gets them derived
    from its finger semantics."""
    specs = hand.description.primitives
    if not specs and hand.description.fingers:
        specs = derive_primitive_specs(hand.description.fingers, dict(zip(hand.joint_names, hand.lower)),
                                       dict(zip(hand.joint_names, hand.upper)))
    return {name: Primitive(hand, name, spec) for name, spec in specs.items()}


def get_primitive(hand: "Hand", name: str) -> Primitive:
    prims = hand.primitives()
    if name not in prims:
        raise ConfigError(unknown_key_message(f"primitive of hand {hand.uid}", name, list(prims)))
    return prims[name]


# ---- derivation from finger semantics (generated hands) -----------------------------------------
PINCH_FINGER_FRACTION = 0.55  # share of the flexion range the index finger closes at close = 1
PINCH_THUMB_FRACTION = 0.6
THUMB_PINCH_FRACTION = 0.85
PUSH_CURL_FRACTION = 0.9
THUMB_TUCK_FRACTION = 0.7  # thumb folded out of the way while pushing
PUSH_LATERAL = 0.03  # [m] Push dy range (see the module doc)
# [m] pinch dz range, and PalmPress's shallowest press: the reset leaves the lowest hand particle over
# the dough 1 cm above its top, so a descent or press of less than 1 cm never touches it
PINCH_DESCENT = (-0.03, -0.01)


def derive_primitive_specs(fingers: dict[str, Finger], lower: dict[str, float], upper: dict[str, float],
                           yaw_range: float = np.pi / 4, press_depth: float = 0.03,
                           push_range: float = 0.05) -> dict[str, PrimitiveSpec]:
    """Primitive maps from finger semantics: convention for generated hands is that the open hand
    is q = 0 (clipped into the limits) and flexion is the positive direction; spread joints stay
    at their open value except on the thumb, whose spread/rotation joints drive opposition.
    Fingers are taken in the order given (index first). Primitives that need a thumb are left out
    of thumbless hands; FingersPinch then pinches the first two fingers."""
    def open_(j):
        return float(np.clip(0.0, lower[j], upper[j]))

    def towards_upper(j, frac):
        return open_(j) + frac * (upper[j] - open_(j))

    def flex(f: Finger, frac: float) -> dict[str, float]:
        return {j: towards_upper(j, frac) for j in f.joints if j not in f.spread_joints}

    thumbs = [f for f in fingers.values() if f.is_thumb]
    others = [(n, f) for n, f in fingers.items() if not f.is_thumb]
    yaw = [-yaw_range, yaw_range]
    specs: dict[str, PrimitiveSpec] = {}
    if others and (thumbs or len(others) >= 2):
        groups = {others[0][0]: flex(others[0][1], PINCH_FINGER_FRACTION)}
        if thumbs:
            groups["thumb"] = {j: towards_upper(j, PINCH_THUMB_FRACTION) for j in thumbs[0].joints}
        else:
            groups[others[1][0]] = flex(others[1][1], PINCH_FINGER_FRACTION)
        specs["FingersPinch"] = PrimitiveSpec(bounds={"yaw": yaw, "close": [0.0, 1.0], "dz": list(PINCH_DESCENT)},
                                              groups=groups)
    if thumbs:
        specs["ThumbPinch"] = PrimitiveSpec(bounds={"yaw": yaw, "close": [0.0, 1.0], "dz": list(PINCH_DESCENT)},
                                            groups={"thumb": {j: towards_upper(j, THUMB_PINCH_FRACTION)
                                                              for j in thumbs[0].joints}})
    specs["PalmPress"] = PrimitiveSpec(bounds={"yaw": yaw, "dz": [-press_depth, PINCH_DESCENT[1]]})
    if others:
        tuck = {j: towards_upper(j, THUMB_TUCK_FRACTION) for t in thumbs for j in t.joints if j not in t.spread_joints}
        specs["Push"] = PrimitiveSpec(
            bounds={"dx": [0.0, push_range], "dy": [-PUSH_LATERAL, PUSH_LATERAL], "n_fingers": [1, len(others)]},
            start=tuck, groups={n: flex(f, PUSH_CURL_FRACTION) for n, f in others})
    return specs
