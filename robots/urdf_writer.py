"""A small URDF writer shared by the generated hands (human, procedural).

A generator builds a `UrdfModel` (links with inertials and collision geometry, joints with limits
and optional mimic coupling) and `write_urdf` turns it into a URDF file plus one OBJ per mesh.
Output is byte-deterministic: floats are printed with a fixed format, elements in insertion order,
meshes with fixed precision, so the same model gives the same bytes (procedural hands rely on it:
same seed -> identical URDF).

Conventions follow the URDF spec: a joint's origin (xyz, rpy) is the pose of the child frame in
the parent link frame at q = 0, rpy is fixed-axis roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)),
the joint axis is expressed in the child frame. Mimic: q_follower = multiplier * q_leader + offset.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from crosshand.core.errors import AssetError

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")


def fmt(x: float) -> str:
    """Fixed float format: 9 significant digits, no negative zero (keeps output byte-stable)."""
    v = float(x)
    if not np.isfinite(v):
        raise AssetError(f"non-finite number {v!r} in URDF model")
    if abs(v) < 1e-14:  # round-off of mesh integrals (1e-23 products of inertia): write a clean zero
        return "0"
    s = format(v, ".9g")
    return "0" if s in ("-0", "0") else s


def fmt_vec(v: Sequence[float]) -> str:
    return " ".join(fmt(x) for x in v)


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Rotation matrix [3,3] -> URDF rpy (R = Rz(y) Ry(p) Rx(r)); pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=np.float64)
    sy = -R[2, 0]
    pitch = np.arcsin(np.clip(sy, -1.0, 1.0))
    if abs(sy) < 1.0 - 1e-12:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: roll and yaw share one axis; put it all into yaw
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass
class Inertial:
    mass: float                      # kg
    com: np.ndarray                  # [3] m, centre of mass in the link frame
    inertia: np.ndarray              # [3,3] kg m^2 about the COM, axes of the link frame

    def check(self, link: str) -> None:
        I = np.asarray(self.inertia, float)
        if not self.mass > 0:
            raise AssetError(f"link {link!r}: mass must be > 0, got {self.mass}")
        if I.shape != (3, 3) or not np.allclose(I, I.T, atol=1e-15):
            raise AssetError(f"link {link!r}: inertia must be a symmetric 3x3 matrix")
        ev = np.linalg.eigvalsh(I)
        # Principal moments of a real body are positive and obey the triangle inequality.
        if ev.min() <= 0 or ev[0] + ev[1] < ev[2] * (1 - 1e-9):
            raise AssetError(f"link {link!r}: inertia is not physical (principal moments {ev})")


@dataclass
class MeshGeometry:
    """Collision mesh, written as meshes/<filename>; vertices [V,3] in metres, faces [F,3]."""
    filename: str
    vertices: np.ndarray
    faces: np.ndarray


@dataclass
class BoxGeometry:
    size: np.ndarray                 # [3] full extents, m


@dataclass
class SphereGeometry:
    radius: float


Geometry = MeshGeometry | BoxGeometry | SphereGeometry


@dataclass
class Collision:
    geometry: Geometry
    xyz: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Link:
    name: str
    inertial: Inertial
    collisions: list[Collision] = field(default_factory=list)


@dataclass
class Mimic:
    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    lower: float = 0.0               # rad (m for prismatic)
    upper: float = 0.0
    effort: float = 10.0             # N m
    velocity: float = 10.0           # rad/s
    mimic: Mimic | None = None


@dataclass
class UrdfModel:
    name: str
    links: list[Link]
    joints: list[Joint]

    def root(self) -> str:
        children = {j.child for j in self.joints}
        roots = [l.name for l in self.links if l.name not in children]
        if len(roots) != 1:
            raise AssetError(f"URDF model {self.name!r}: expected one root link, found {roots}")
        return roots[0]

    def validate(self) -> None:
        """Tree structure, unique names, sane limits, mimic targets; raise AssetError naming the element."""
        names = [l.name for l in self.links]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise AssetError(f"URDF model {self.name!r}: duplicate link names {sorted(dup)}")
        jnames = [j.name for j in self.joints]
        dupj = {n for n in jnames if jnames.count(n) > 1}
        if dupj:
            raise AssetError(f"URDF model {self.name!r}: duplicate joint names {sorted(dupj)}")
        link_set = set(names)
        seen_child: set[str] = set()
        for j in self.joints:
            where = f"URDF model {self.name!r}, joint {j.name!r}"
            if j.type not in JOINT_TYPES:
                raise AssetError(f"{where}: type {j.type!r} not one of {JOINT_TYPES}")
            for end in (j.parent, j.child):
                if end not in link_set:
                    raise AssetError(f"{where}: link {end!r} does not exist")
            if j.child in seen_child:
                raise AssetError(f"{where}: link {j.child!r} has two parent joints")
            seen_child.add(j.child)
            if j.type in ("revolute", "prismatic", "continuous"):
                n = np.linalg.norm(j.axis)
                if abs(n - 1.0) > 1e-9:
                    raise AssetError(f"{where}: axis {list(j.axis)} is not a unit vector")
            if j.type in ("revolute", "prismatic") and not j.lower < j.upper:
                raise AssetError(f"{where}: lower limit {j.lower} must be below upper {j.upper}")
            if j.mimic is not None:
                leaders = {k.name: k for k in self.joints}
                lead = leaders.get(j.mimic.joint)
                if lead is None or lead.type == "fixed" or lead.mimic is not None:
                    raise AssetError(f"{where}: mimic leader {j.mimic.joint!r} must be an actuated joint")
        root = self.root()
        # every link reachable from the root (no cycles, no islands)
        kids: dict[str, list[str]] = {}
        for j in self.joints:
            kids.setdefault(j.parent, []).append(j.child)
        reach, stack = set(), [root]
        while stack:
            n = stack.pop()
            if n in reach:
                raise AssetError(f"URDF model {self.name!r}: cycle through link {n!r}")
            reach.add(n)
            stack.extend(kids.get(n, []))
        if reach != link_set:
            raise AssetError(f"URDF model {self.name!r}: links not connected to root: "
                             f"{sorted(link_set - reach)}")
        for l in self.links:
            l.inertial.check(l.name)


def _origin(parent: ET.Element, xyz: np.ndarray, rpy: np.ndarray) -> None:
    ET.SubElement(parent, "origin", {"xyz": fmt_vec(xyz), "rpy": fmt_vec(rpy)})


def urdf_string(model: UrdfModel, mesh_dir: str = "meshes") -> str:
    """The URDF XML text of `model` (validated first); mesh paths are `mesh_dir/<filename>`."""
    model.validate()
    robot = ET.Element("robot", {"name": model.name})
    for link in model.links:
        el = ET.SubElement(robot, "link", {"name": link.name})
        inn = ET.SubElement(el, "inertial")
        _origin(inn, link.inertial.com, np.zeros(3))
        ET.SubElement(inn, "mass", {"value": fmt(link.inertial.mass)})
        I = np.asarray(link.inertial.inertia, float)
        ET.SubElement(inn, "inertia", {
            "ixx": fmt(I[0, 0]), "ixy": fmt(I[0, 1]), "ixz": fmt(I[0, 2]),
            "iyy": fmt(I[1, 1]), "iyz": fmt(I[1, 2]), "izz": fmt(I[2, 2])})
        for col in link.collisions:
            c = ET.SubElement(el, "collision")
            _origin(c, col.xyz, col.rpy)
            g = ET.SubElement(c, "geometry")
            geo = col.geometry
            if isinstance(geo, MeshGeometry):
                ET.SubElement(g, "mesh", {"filename": f"{mesh_dir}/{geo.filename}"})
            elif isinstance(geo, BoxGeometry):
                ET.SubElement(g, "box", {"size": fmt_vec(geo.size)})
            elif isinstance(geo, SphereGeometry):
                ET.SubElement(g, "sphere", {"radius": fmt(geo.radius)})
            else:
                raise AssetError(f"link {link.name!r}: unsupported geometry {type(geo).__name__}")
    for j in model.joints:
        el = ET.SubElement(robot, "joint", {"name": j.name, "type": j.type})
        _origin(el, j.xyz, j.rpy)
        ET.SubElement(el, "parent", {"link": j.parent})
        ET.SubElement(el, "child", {"link": j.child})
        if j.type != "fixed":
            ET.SubElement(el, "axis", {"xyz": fmt_vec(j.axis)})
        if j.type in ("revolute", "prismatic"):
            ET.SubElement(el, "limit", {"lower": fmt(j.lower), "upper": fmt(j.upper),
                                        "effort": fmt(j.effort), "velocity": fmt(j.velocity)})
        if j.mimic is not None:
            ET.SubElement(el, "mimic", {"joint": j.mimic.joint, "multiplier": fmt(j.mimic.multiplier),
                                        "offset": fmt(j.mimic.offset)})
    ET.indent(robot, space="  ")
    return ET.tostring(robot, encoding="unicode") + "\n"


def obj_string(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ text with micrometre precision (deterministic; no normals or materials)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise AssetError(f"mesh must be vertices [V,3] and faces [F,3], got {v.shape}, {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise AssetError("mesh face indices out of range")
    v = v + 0.0  # no negative zeros
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    return "\n".join(lines) + "\n"


def write_urdf(model: UrdfModel, path: str | os.PathLike, mesh_dir: str = "meshes") -> Path:
    """Write `model` as URDF at `path`, its meshes as OBJ under `path.parent/mesh_dir`. Returns path."""
    p = Path(path)
    text = urdf_string(model, mesh_dir)
    (p.parent / mesh_dir).mkdir(parents=True, exist_ok=True)
    written: set[str] = set()
    for link in model.links:
        for col in link.collisions:
            geo = col.geometry
            if isinstance(geo, MeshGeometry):
                if geo.filename in written:
                    raise AssetError(f"link {link.name!r}: mesh file name {geo.filename!r} used twice")
                written.add(geo.filename)
                (p.parent / mesh_dir / geo.filename).write_text(obj_string(geo.vertices, geo.faces))
    p.write_text(text)
    return p
