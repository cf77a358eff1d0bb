"""The hand description: everything the project needs to know about a hand besides its URDF.

A hand is a URDF (+ meshes) and a `HandDescription`. Robot hands have one YAML file each in
`configs/hands/<uid>.yaml`; generated hands (human, procedural/<seed>) build the same dataclass in
code and write their URDF into the cache. Both are decoded/validated the same way
(`crosshand.core.config.decode_config`, unknown keys are errors).

Conventions (stated once, see robots/README.md):
- Joint values in rad (revolute) or m (prismatic). `joints` lists the actuated joints in the order
  of every joint vector q [dof] in the project; mimic joints are not listed (they follow their
  leader: q_follower = multiplier * q_leader + offset) and limits come from the URDF.
- `wrist_mount` is the pose of the hand's `base_link` in the wrist (arm flange) frame. With the
  identity wrist pose the palm faces down (-z, world) and the fingers point along +x.
- For generated hands, flexion is the positive joint direction (closing = toward the upper limit);
  `Finger.spread_joints` are abduction joints that do not close the finger.

The URDF-dependent checks (joint names exist, dof matches, limits) happen when the hand is loaded
(`crosshand.robots.hand.Hand`); `HandDescription.validate` checks what can be checked without the URDF.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from crosshand.core.errors import ConfigError

PRIMITIVE_NAMES = ("FingersPinch", "PalmPress", "ThumbPinch", "Push")
PARTICLE_GEOMETRIES = ("collision", "visual")


@dataclass
class WristMount:
    """Pose of base_link in the wrist/flange frame: x_wrist = T(pos, quat) @ x_base."""
    pos: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m
    quat: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])  # wxyz


@dataclass
class PDGains:
    """Joint drive: tau = stiffness * (q_target - q) + damping * (qd_target - qd), |tau| <= force_limit."""
    stiffness: float = 1.0  # N m / rad (revolute) or N / m (prismatic)
    damping: float = 0.05  # N m s / rad or N s / m
    force_limit: float = 10.0  # N m or N


@dataclass
class PDOverride:
    """Per-joint override; fields left unset keep the hand-wide value."""
    stiffness: Optional[float] = None
    damping: Optional[float] = None
    force_limit: Optional[float] = None


@dataclass
class PDConfig:
    stiffness: float = 1.0
    damping: float = 0.05
    force_limit: float = 10.0
    overrides: dict[str, PDOverride] = field(default_factory=dict)  # joint name -> override
    # The driven 6-DoF wrist (virtual prismatic x, y, z + revolute yaw, pitch, roll joints in SAPIEN).
    wrist_linear: PDGains = field(default_factory=lambda: PDGains(2.0e4, 4.0e2, 1.0e3))  # N/m, N s/m, N
    wrist_angular: PDGains = field(default_factory=lambda: PDGains(2.0e3, 4.0e1, 2.0e2))  # N m/rad, ..., N m

    def gains(self, joint: str) -> PDGains:
        o = self.overrides.get(joint, PDOverride())
        return PDGains(self.stiffness if o.stiffness is None else o.stiffness,
                       self.damping if o.damping is None else o.damping,
                       self.force_limit if o.force_limit is None else o.force_limit)


@dataclass
class ParticleConfig:
    count: int = 600  # total surface particles of the hand (Ne)
    min_per_link: int = 8  # every link with geometry gets at least this many
    seed: int = 0
    geometry: str = "collision"  # which link geometry to sample: collision | visual


@dataclass
class Finger:
    joints: list[str] = field(default_factory=list)  # actuated joints, proximal -> distal
    tip_link: str = ""
    is_thumb: bool = False
    spread_joints: list[str] = field(default_factory=list)  # subset of joints: abduction, not closing


@dataclass
class PrimitiveSpec:
    """Map from a primitive's low-dimensional parameters to joint and wrist trajectories.

    bounds: parameter name -> [low, high]; the names are fixed per primitive (robots/primitives.py):
        FingersPinch: yaw [rad], close [0..1], dz [m]   ThumbPinch: yaw [rad], close [0..1], dz [m]
        PalmPress:    yaw [rad], dz [m]                 Push:       dx [m], dy [m], n_fingers [count]
        (the pinches' dz is the descent of their approach phase, PalmPress's the press)
    start: joint -> value at the start of the primitive (joints not listed: the hand's rest pose).
    groups: group name -> {joint: closed value}. A group's joints move linearly from their start
        value toward the closed value by the closing amount (FingersPinch/ThumbPinch: `close`;
        Push: groups are the fingers in contact order, the first n_fingers stay at start, the
        others close fully so only n_fingers touch).
    rotate_fraction: share of the trajectory spent on the approach, turning the wrist to `yaw`
        (and lowering it by a pinch's dz), before the fingers/palm act (the rest of the steps).
    yaw_pivot: [m] the point (wrist frame) the yaw turns the hand about; null: the centre of the
        palm's and fingers' particles in the start pose (robots/primitives.py), [0, 0]: the wrist.
    start_pitch: [rad] tilt of the wrist about its own y axis in the primitive's start pose
        (positive: fingers down), which the task env resets the hand to (a task's primitives share
        one value). Shadow uses it: level, its forearm holds the palm over the dough and the
        fingers over the box.
    """
    bounds: dict[str, list[float]] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    groups: dict[str, dict[str, float]] = field(default_factory=dict)
    rotate_fraction: float = 0.3
    start_pitch: float = 0.0
    yaw_pivot: Optional[list[float]] = None  # [m] wrist frame (x, y[, z]); None: the palm+fingers centre


PRIMITIVE_PARAMS = {
    "FingersPinch": ("yaw", "close", "dz"),
    "ThumbPinch": ("yaw", "close", "dz"),
    "PalmPress": ("yaw", "dz"),
    "Push": ("dx", "dy", "n_fingers"),
}


@dataclass
class HandDescription:
    uid: str = ""
    urdf: str = ""  # relative to the asset root (robot hands) or absolute (generated hands, cache)
    source: str = ""  # e.g. "dex-urdf ability_hand", "generated: procedural seed 7"
    dof: int = 0
    joints: list[str] = field(default_factory=list)  # actuated joints, in q order
    base_link: str = ""
    wrist_mount: WristMount = field(default_factory=WristMount)
    rest_pose: dict[str, float] = field(default_factory=dict)  # joint -> value; others 0 clipped to limits
    pd: PDConfig = field(default_factory=PDConfig)
    particles: ParticleConfig = field(default_factory=ParticleConfig)
    fingers: dict[str, Finger] = field(default_factory=dict)  # radial -> ulnar after the thumb: index first
    primitives: dict[str, PrimitiveSpec] = field(default_factory=dict)
    inertia: str = "auto"  # SAPIEN inertia: urdf | recompute | auto (recompute only invalid ones)

    def validate(self) -> None:
        where = f"hand {self.uid or '?'}"

        def bad(msg: str) -> ConfigError:
            return ConfigError(f"{where}: {msg}")

        if not self.uid:
            raise bad("uid is empty")
        if not self.urdf:
            raise bad("urdf is empty")
        if self.dof <= 0:
            raise bad(f"dof must be positive, got {self.dof}")
        if len(self.joints) != self.dof:
            raise bad(f"dof is {self.dof} but joints lists {len(self.joints)} names")
        if len(set(self.joints)) != len(self.joints):
            raise bad("joints has duplicate names")
        if not self.base_link:
            raise bad("base_link is empty")
        if len(self.wrist_mount.pos) != 3:
            raise bad(f"wrist_mount.pos needs 3 numbers, got {self.wrist_mount.pos}")
        if len(self.wrist_mount.quat) != 4 or math.sqrt(sum(x * x for x in self.wrist_mount.quat)) < 1e-9:
            raise bad(f"wrist_mount.quat needs 4 numbers (wxyz, nonzero), got {self.wrist_mount.quat}")
        known = set(self.joints)
        for name in list(self.rest_pose) + list(self.pd.overrides):
            if name not in known:
                raise bad(f"{name!r} in rest_pose/pd.overrides is not an actuated joint; joints: {self.joints}")
        for label, g in [("pd", self.pd.gains(self.joints[0]))] + [
                (f"pd.overrides.{j}", self.pd.gains(j)) for j in self.pd.overrides] + [
                ("pd.wrist_linear", self.pd.wrist_linear), ("pd.wrist_angular", self.pd.wrist_angular)]:
            if g.stiffness < 0 or g.damping < 0 or g.force_limit <= 0:
                raise bad(f"{label}: stiffness/damping must be >= 0 and force_limit > 0, got {g}")
        p = self.particles
        if p.count <= 0 or p.min_per_link < 0:
            raise bad(f"particles.count must be > 0 and min_per_link >= 0, got {p.count}, {p.min_per_link}")
        if p.geometry not in PARTICLE_GEOMETRIES:
            raise bad(f"particles.geometry {p.geometry!r}: choose one of {PARTICLE_GEOMETRIES}")
        if self.inertia not in ("urdf", "recompute", "auto"):
            raise bad(f"inertia {self.inertia!r}: choose urdf, recompute or auto")
        for fname, f in self.fingers.items():
            for j in f.joints + f.spread_joints:
                if j not in known:
                    raise bad(f"fingers.{fname}: {j!r} is not an actuated joint")
            if not set(f.spread_joints) <= set(f.joints):
                raise bad(f"fingers.{fname}: spread_joints must be a subset of joints")
            if not f.tip_link:
                raise bad(f"fingers.{fname}: tip_link is empty")
        for pname, spec in self.primitives.items():
            if pname not in PRIMITIVE_PARAMS:
                raise bad(f"unknown primitive {pname!r}; known primitives: {', '.join(PRIMITIVE_NAMES)}")
            want = set(PRIMITIVE_PARAMS[pname])
            if set(spec.bounds) != want:
                raise bad(f"primitives.{pname}.bounds must give exactly {sorted(want)}, got {sorted(spec.bounds)}")
            for k, b in spec.bounds.items():
                if len(b) != 2 or not b[0] <= b[1]:
                    raise bad(f"primitives.{pname}.bounds.{k} must be [low, high] with low <= high, got {b}")
            for j in list(spec.start) + [j for g in spec.groups.values() for j in g]:
                if j not in known:
                    raise bad(f"primitives.{pname}: {j!r} is not an actuated joint")
            if not 0.0 <= spec.rotate_fraction < 1.0:
                raise bad(f"primitives.{pname}.rotate_fraction must be in [0, 1), got {spec.rotate_fraction}")
            if spec.yaw_pivot is not None and len(spec.yaw_pivot) not in (2, 3):
                raise bad(f"primitives.{pname}.yaw_pivot must be [x, y] or [x, y, z] in metres, got {spec.yaw_pivot}")
            if not abs(spec.start_pitch) <= 1.2:
                raise bad(f"primitives.{pname}.start_pitch must be an angle within +-1.2 rad, got {spec.start_pitch}")
            if pname == "Push":
                lo, hi = spec.bounds["n_fingers"]
                if lo < 0 or hi > len(spec.groups):
                    raise bad(f"primitives.Push.bounds.n_fingers {spec.bounds['n_fingers']} must lie in "
                              f"[0, {len(spec.groups)}] (one group per finger)")
