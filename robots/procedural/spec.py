"""The kinematic and geometric spec of a generated hand (human or procedural), before it becomes URDF.

Frames (all right-handed, SI units):
- hand frame (the URDF root link `palm`): origin at the wrist (centre of the distal wrist crease),
  +z distal (wrist -> fingertips), +x volar (out of the palm), +y radial (towards the thumb of a
  right hand). The hand's wrist mount places this frame on the arm's flange.
- a finger's rest frame (`FingerSpec.base_xyz/base_rpy`, in the hand frame) sits at its most
  proximal joint: +z along the first segment, +x towards the finger pad (flexion side), +y = z x x.
- every segment frame sits at its proximal joint with the same axis meaning, so a flexion joint
  has axis +y (positive angle curls z towards the pad) and an abduction joint has axis +x.

A segment carries the joints at its proximal end (one, or two for the biaxial MCP/CMC joints,
applied in the listed order); its geometry is a capsule of elliptical cross-section from its joint
to the next joint (or, for the last segment, ending with its rounded cap at the fingertip).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from crosshand.core.errors import ConfigError

FLEX_AXIS = (0.0, 1.0, 0.0)
ABD_AXIS = (1.0, 0.0, 0.0)


@dataclass
class JointSpec:
    name: str                        # full joint name, e.g. "index_mcp_flex"
    axis: tuple[float, float, float]  # unit axis in the segment frame
    lower: float                     # rad
    upper: float                     # rad
    mimic_of: str | None = None      # leader joint name (URDF <mimic>), or None if actuated
    mimic_multiplier: float = 1.0
    kind: str = "flex"               # "flex" or "abd": semantics for primitives


@dataclass
class SegmentSpec:
    name: str                        # link name, e.g. "index_proximal"
    length: float                    # m, proximal joint -> next joint (or fingertip)
    breadth: float                   # m, radial-ulnar width at the proximal end
    depth: float                     # m, dorsal-volar thickness at the proximal end
    joints: list[JointSpec]          # 1 or 2 joints at the proximal end, applied in order
    taper: float = 1.0               # width at the distal end / width at the proximal end


@dataclass
class FingerSpec:
    name: str
    is_thumb: bool
    base_xyz: tuple[float, float, float]   # m, in the hand frame
    base_rpy: tuple[float, float, float]   # rad, URDF rpy of the finger rest frame
    segments: list[SegmentSpec]


@dataclass
class PalmSpec:
    """A rounded convex palm: the convex hull of spheres of `radius` centred at `points` [N,3]."""
    points: list[tuple[float, float, float]]
    radius: float


@dataclass
class HandSpec:
    name: str
    palm: PalmSpec
    fingers: list[FingerSpec]
    density: float = 1100.0          # kg/m^3, soft tissue + bone average (~1.1 g/cm^3)
    joint_effort: float = 5.0        # N m, URDF effort limit per joint
    joint_velocity: float = 10.0     # rad/s
    extras: dict = field(default_factory=dict)   # generator parameters, echoed into the source

    def joint_names(self) -> list[str]:
        return [j.name for f in self.fingers for s in f.segments for j in s.joints]

    def actuated_joint_names(self) -> list[str]:
        return [j.name for f in self.fingers for s in f.segments for j in s.joints if j.mimic_of is None]

    def validate(self) -> None:
        """Raise ConfigError naming the hand, finger, segment and quantity that is wrong."""
        where = f"hand {self.name!r}"
        if not self.fingers:
            raise ConfigError(f"{where}: needs at least one finger")
        if not self.density > 0:
            raise ConfigError(f"{where}: density must be > 0 kg/m^3, got {self.density}")
        pts = np.asarray(self.palm.points, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
            raise ConfigError(f"{where}: palm.points must be at least 4 points [N,3], got shape {pts.shape}")
        if not self.palm.radius > 0:
            raise ConfigError(f"{where}: palm.radius must be > 0 m, got {self.palm.radius}")
        names = [f.name for f in self.fingers]
        if len(set(names)) != len(names):
            raise ConfigError(f"{where}: duplicate finger names {names}")
        all_joints = self.joint_names()
        if len(set(all_joints)) != len(all_joints):
            raise ConfigError(f"{where}: duplicate joint names")
        for f in self.fingers:
            fw = f"{where}, finger {f.name!r}"
            if not f.segments:
                raise ConfigError(f"{fw}: needs at least one segment")
            for s in f.segments:
                sw = f"{fw}, segment {s.name!r}"
                for q in ("length", "breadth", "depth", "taper"):
                    v = getattr(s, q)
                    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                        raise ConfigError(f"{sw}: {q} must be a positive number, got {v!r}")
                if not 1 <= len(s.joints) <= 2:
                    raise ConfigError(f"{sw}: needs 1 or 2 joints at its proximal end, got {len(s.joints)}")
                for j in s.joints:
                    jw = f"{sw}, joint {j.name!r}"
                    if abs(np.linalg.norm(j.axis) - 1.0) > 1e-9:
                        raise ConfigError(f"{jw}: axis {j.axis} is not a unit vector")
                    if not (-math.pi <= j.lower < j.upper <= math.pi):
                        raise ConfigError(f"{jw}: limits [{j.lower}, {j.upper}] rad must satisfy "
                                          f"-pi <= lower < upper <= pi")
                    if j.kind not in ("flex", "abd"):
                        raise ConfigError(f"{jw}: kind {j.kind!r} must be 'flex' or 'abd'")
                    if j.mimic_of is not None and j.mimic_of not in all_joints:
                        raise ConfigError(f"{jw}: mimics unknown joint {j.mimic_of!r}")
            # Capsule caps reach half a width past each joint: a segment must be long enough that
            # its neighbours' caps do not meet (they are not parent and child, so they would
            # collide), and the last one must hold its own tip cap.
            segs = f.segments
            for k in range(1, len(segs) - 1):
                reach = segs[k - 1].breadth * segs[k - 1].taper / 2 + segs[k + 1].breadth / 2
                if segs[k].length <= reach:
                    raise ConfigError(f"{fw}, segment {segs[k].name!r}: length {segs[k].length:.4f} m must exceed "
                                      f"{reach:.4f} m, the caps of its neighbours")
            if segs[-1].length <= segs[-1].breadth * segs[-1].taper / 2:
                raise ConfigError(f"{fw}, segment {segs[-1].name!r}: length {segs[-1].length:.4f} m is shorter "
                                  f"than its tip cap")
