"""URDF parsing into plain dataclasses, with errors that name the file and the element.

Only what the project uses is read: links (visual/collision geometry, inertial), joints (type,
origin, axis, limits, dynamics, mimic). Mesh files are resolved relative to the URDF's folder
(a `package://name/` prefix is stripped) and must exist. Transforms are 4x4 float64 matrices
T_parent_child (x_parent = T @ x_child); URDF rpy is fixed-axis roll-pitch-yaw, R = Rz Ry Rx.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from crosshand.core.errors import AssetError

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
GEOMETRY_KINDS = ("box", "sphere", "cylinder", "capsule", "mesh")


def rpy_matrix(rpy) -> np.ndarray:
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def make_transform(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(xyz, dtype=np.float64)
    return T


@dataclass
class Geometry:
    kind: str  # box | sphere | cylinder | capsule | mesh
    origin: np.ndarray  # [4,4] geometry frame in the link frame
    size: np.ndarray = field(default_factory=lambda: np.zeros(0))  # box: full extents [3]; sphere: [r]; cylinder/capsule: [r, length]
    mesh_path: Optional[Path] = None
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))

    def describe(self) -> str:
        return f"mesh {self.mesh_path.name}" if self.kind == "mesh" else f"{self.kind} {self.size.tolist()}"


@dataclass
class Inertial:
    mass: float
    origin: np.ndarray  # [4,4] centre-of-mass frame in the link frame
    inertia: np.ndarray  # [3,3] about the COM, in the inertial frame


@dataclass
class UrdfLink:
    name: str
    visuals: list[Geometry] = field(default_factory=list)
    collisions: list[Geometry] = field(default_factory=list)
    inertial: Optional[Inertial] = None


@dataclass
class Mimic:
    leader: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # [4,4] child frame in the parent frame at q = 0
    axis: np.ndarray  # [3] unit, in the child (= joint) frame
    lower: float = -np.inf
    upper: float = np.inf
    effort: float = np.inf
    velocity: float = np.inf
    damping: float = 0.0
    friction: float = 0.0
    mimic: Optional[Mimic] = None
    xyz: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the origin as written in the file
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def movable(self) -> bool:
        return self.type != "fixed"


@dataclass
class UrdfRobot:
    path: Path
    name: str
    text: str  # the XML as read (pytorch-kinematics parses it again)
    links: dict[str, UrdfLink]
    joints: dict[str, UrdfJoint]  # in file order
    root: str
    link_order: list[str]  # breadth-first from the root; the link axis of every [.., L, ..] array

    def parent_joint(self, link: str) -> Optional[UrdfJoint]:
        return self._parent_joint.get(link)

    def __post_init__(self):
        self._parent_joint = {j.child: j for j in self.joints.values()}

    def movable_joints(self) -> list[UrdfJoint]:
        return [j for j in self.joints.values() if j.movable]

    def fixed_transform(self, ancestor: str, link: str) -> np.ndarray:
        """T_ancestor_link through fixed joints only (AssetError if a movable joint is in between)."""
        T = np.eye(4)
        cur = link
        while cur != ancestor:
            j = self.parent_joint(cur)
            if j is None:
                raise AssetError(f"{self.path}: link {link!r} is not below {ancestor!r}")
            if j.movable:
                raise AssetError(f"{self.path}: joint {j.name!r} between {ancestor!r} and {link!r} is "
                                 f"movable; base_link must hang from the URDF root through fixed joints only")
            T = j.origin @ T
            cur = j.parent
        return T


def _floats(text: Optional[str], n: int, where: str, default=None) -> np.ndarray:
    if text is None:
        if default is None:
            raise AssetError(f"{where}: missing value")
        return np.asarray(default, dtype=np.float64)
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        raise AssetError(f"{where}: {text!r} is not a list of numbers") from None
    if len(vals) != n:
        raise AssetError(f"{where}: expected {n} numbers, got {text!r}")
    return np.asarray(vals, dtype=np.float64)


def _origin_xyz_rpy(el, where: str) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.zeros(3), np.zeros(3)
    return (_floats(o.get("xyz"), 3, f"{where} <origin xyz>", (0, 0, 0)),
            _floats(o.get("rpy"), 3, f"{where} <origin rpy>", (0, 0, 0)))


def _origin(el, where: str) -> np.ndarray:
    return make_transform(*_origin_xyz_rpy(el, where))


def resolve_mesh(filename: str, urdf_dir: Path) -> Path:
    name = filename
    if name.startswith("package://"):
        name = name[len("package://"):].split("/", 1)[-1]
    elif name.startswith("file://"):
        name = name[len("file://"):]
    p = Path(name)
    return p if p.is_absolute() else urdf_dir / p


def _geometry(el, urdf: Path, where: str) -> Geometry:
    g = el.find("geometry")
    if g is None or len(g) == 0:
        raise AssetError(f"{urdf}: {where} has no <geometry>")
    shape = g[0]
    origin = _origin(el, where)
    kind = shape.tag
    if kind == "box":
        return Geometry("box", origin, _floats(shape.get("size"), 3, f"{urdf}: {where} <box size>"))
    if kind == "sphere":
        return Geometry("sphere", origin, _floats(shape.get("radius"), 1, f"{urdf}: {where} <sphere radius>"))
    if kind in ("cylinder", "capsule"):
        r = _floats(shape.get("radius"), 1, f"{urdf}: {where} <{kind} radius>")
        length = _floats(shape.get("length"), 1, f"{urdf}: {where} <{kind} length>")
        return Geometry(kind, origin, np.concatenate([r, length]))
    if kind == "mesh":
        fn = shape.get("filename")
        if not fn:
            raise AssetError(f"{urdf}: {where} <mesh> has no filename")
        path = resolve_mesh(fn, urdf.parent)
        if not path.is_file():
            raise AssetError(f"{urdf}: {where} <mesh filename={fn!r}>: mesh file missing ({path})")
        scale = _floats(shape.get("scale"), 3, f"{urdf}: {where} <mesh scale>", (1, 1, 1))
        return Geometry("mesh", origin, mesh_path=path, scale=scale)
    raise AssetError(f"{urdf}: {where} has unsupported geometry <{kind}>; supported: {', '.join(GEOMETRY_KINDS)}")


def _inertial(el, urdf: Path, where: str) -> Optional[Inertial]:
    i = el.find("inertial")
    if i is None:
        return None
    m = i.find("mass")
    mass = float(_floats(m.get("value") if m is not None else None, 1, f"{urdf}: {where} <inertial><mass>", [0.0])[0])
    I = np.zeros((3, 3))
    ie = i.find("inertia")
    if ie is not None:
        vals = {k: float(_floats(ie.get(k), 1, f"{urdf}: {where} <inertia {k}>", [0.0])[0])
                for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        I = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]],
                      [vals["ixy"], vals["iyy"], vals["iyz"]],
                      [vals["ixz"], vals["iyz"], vals["izz"]]])
    return Inertial(mass, _origin(i, f"{urdf}: {where} <inertial>"), I)


def _joint(el, urdf: Path) -> UrdfJoint:
    name = el.get("name")
    where = f"joint {name!r}"
    if not name:
        raise AssetError(f"{urdf}: a <joint> (line {el.sourceline}) has no name")
    jtype = el.get("type")
    if jtype not in SUPPORTED_JOINT_TYPES:
        raise AssetError(f"{urdf}: {where} has unknown or unsupported type {jtype!r}; "
                         f"supported: {', '.join(SUPPORTED_JOINT_TYPES)}")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise AssetError(f"{urdf}: {where} needs <parent link=...> and <child link=...>")
    axis_el = el.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, f"{urdf}: {where} <axis>", (1, 0, 0))
    if jtype != "fixed":
        n = np.linalg.norm(axis)
        if n < 1e-9:
            raise AssetError(f"{urdf}: {where} <axis> is zero")
        axis = axis / n
    xyz, rpy = _origin_xyz_rpy(el, f"{urdf}: {where}")
    j = UrdfJoint(name, jtype, parent.get("link"), child.get("link"), make_transform(xyz, rpy), axis, xyz=xyz, rpy=rpy)
    lim = el.find("limit")
    if jtype in ("revolute", "prismatic"):
        if lim is None:
            raise AssetError(f"{urdf}: {where} ({jtype}) has no <limit>")
        j.lower = float(_floats(lim.get("lower"), 1, f"{urdf}: {where} <limit lower>", [0.0])[0])
        j.upper = float(_floats(lim.get("upper"), 1, f"{urdf}: {where} <limit upper>", [0.0])[0])
        if j.lower > j.upper:
            raise AssetError(f"{urdf}: {where} <limit> lower {j.lower} > upper {j.upper}")
    if lim is not None:
        j.effort = float(_floats(lim.get("effort"), 1, f"{urdf}: {where} <limit effort>", [np.inf])[0])
        j.velocity = float(_floats(lim.get("velocity"), 1, f"{urdf}: {where} <limit velocity>", [np.inf])[0])
    dyn = el.find("dynamics")
    if dyn is not None:
        j.damping = float(_floats(dyn.get("damping"), 1, f"{urdf}: {where} <dynamics damping>", [0.0])[0])
        j.friction = float(_floats(dyn.get("friction"), 1, f"{urdf}: {where} <dynamics friction>", [0.0])[0])
    mim = el.find("mimic")
    if mim is not None:
        if not mim.get("joint"):
            raise AssetError(f"{urdf}: {where} <mimic> has no joint attribute")
        j.mimic = Mimic(mim.get("joint"),
                        float(_floats(mim.get("multiplier"), 1, f"{urdf}: {where} <mimic multiplier>", [1.0])[0]),
                        float(_floats(mim.get("offset"), 1, f"{urdf}: {where} <mimic offset>", [0.0])[0]))
    return j


def load_urdf(path: str | Path) -> UrdfRobot:
    """Parse and check a URDF: AssetError naming the file and element on any problem."""
    from lxml import etree

    path = Path(path)
    if not path.is_file():
        raise AssetError(f"URDF file missing: {path}")
    text = path.read_text()
    try:
        root_el = etree.fromstring(text.encode())
    except etree.XMLSyntaxError as e:
        raise AssetError(f"{path}: malformed XML: {e}") from None
    if root_el.tag != "robot":
        raise AssetError(f"{path}: top-level element is <{root_el.tag}>, expected <robot>")
    links: dict[str, UrdfLink] = {}
    for el in root_el.findall("link"):
        name = el.get("name")
        if not name:
            raise AssetError(f"{path}: a <link> (line {el.sourceline}) has no name")
        if name in links:
            raise AssetError(f"{path}: link {name!r} is defined twice")
        where = f"link {name!r}"
        links[name] = UrdfLink(
            name,
            visuals=[_geometry(v, path, f"{where} <visual>") for v in el.findall("visual")],
            collisions=[_geometry(c, path, f"{where} <collision>") for c in el.findall("collision")],
            inertial=_inertial(el, path, where))
    joints: dict[str, UrdfJoint] = {}
    for el in root_el.findall("joint"):
        j = _joint(el, path)
        if j.name in joints:
            raise AssetError(f"{path}: joint {j.name!r} is defined twice")
        for ln in (j.parent, j.child):
            if ln not in links:
                raise AssetError(f"{path}: joint {j.name!r} refers to unknown link {ln!r}")
        joints[j.name] = j
    for j in joints.values():
        if j.mimic is not None:
            leader = joints.get(j.mimic.leader)
            if leader is None or not leader.movable:
                raise AssetError(f"{path}: joint {j.name!r} <mimic joint={j.mimic.leader!r}>: no such movable joint")
            if leader.mimic is not None:
                raise AssetError(f"{path}: joint {j.name!r} mimics {leader.name!r}, itself a mimic joint (unsupported)")
    children: dict[str, list[str]] = {n: [] for n in links}
    has_parent: dict[str, str] = {}
    for j in joints.values():
        if j.child in has_parent:
            raise AssetError(f"{path}: link {j.child!r} is the child of two joints "
                             f"({has_parent[j.child]!r} and {j.name!r})")
        has_parent[j.child] = j.name
        children[j.parent].append(j.child)
    roots = [n for n in links if n not in has_parent]
    if len(roots) != 1:
        raise AssetError(f"{path}: expected one root link, found {roots or 'none (a cycle)'}")
    order, queue = [], [roots[0]]
    while queue:
        n = queue.pop(0)
        order.append(n)
        queue.extend(children[n])
    if len(order) != len(links):
        raise AssetError(f"{path}: links {sorted(set(links) - set(order))} are not connected to the root")
    return UrdfRobot(path, root_el.get("name") or path.stem, text, links, joints, roots[0], order)
