"""HandSpec -> URDF model + finger semantics (shared by the human and the procedural hands).

Tree: `palm` (root, hand frame) -> per finger a serial chain. A biaxial joint (MCP, CMC) becomes
two revolute joints at one point with a geometry-free intermediate link (`<segment>_<kind>_link`)
between them; the last segment gets a fixed `<finger>_tip` site link at the fingertip so primitives
and tests can ask for fingertip positions by link name.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.robots.procedural.spec import HandSpec
from crosshand.robots.urdf_writer import Collision, Inertial, Joint, Link, MeshGeometry, Mimic, UrdfModel

PALM_LINK = "palm"


@dataclass
class FingerSemantics:
    name: str
    is_thumb: bool
    joints: list[str]          # actuated joints of this finger, proximal to distal
    flex_joints: list[str]     # the subset that curls the finger (closing primitives move these)
    abd_joints: list[str]      # the subset that spreads it sideways (kept near zero when closing)
    mimic_joints: list[str]    # followers (URDF mimic), not actuated
    tip_link: str
    links: list[str]           # links with geometry, proximal to distal


def finger_semantics(spec: HandSpec) -> list[FingerSemantics]:
    """Per finger: its joints by role, tip site and geometry links (no meshes needed)."""
    out = []
    for f in spec.fingers:
        sem = FingerSemantics(f.name, f.is_thumb, [], [], [], [], f"{f.name}_tip", [s.name for s in f.segments])
        for s in f.segments:
            for j in s.joints:
                if j.mimic_of:
                    sem.mimic_joints.append(j.name)
                else:
                    sem.joints.append(j.name)
                    (sem.flex_joints if j.kind == "flex" else sem.abd_joints).append(j.name)
        out.append(sem)
    return out


def geometric_parents(spec: HandSpec) -> dict[str, str]:
    """Link -> the nearest ancestor link with geometry (the one it may touch at its joint)."""
    parent = {}
    for f in spec.fingers:
        prev = PALM_LINK
        for s in f.segments:
            parent[s.name] = prev
            prev = s.name
    return parent


@dataclass
class BuiltHand:
    model: UrdfModel
    meshes: dict[str, object]            # link name -> trimesh in the link frame


def _link(name: str, mp, mesh=None) -> Link:
    cols = []
    if mesh is not None:
        cols.append(Collision(MeshGeometry(f"{name}.obj", np.asarray(mesh.vertices), np.asarray(mesh.faces))))
    return Link(name, Inertial(mp.mass, mp.com, mp.inertia), cols)


def build_hand(spec: HandSpec) -> BuiltHand:
    """Turn a validated spec into a URDF model with its meshes (trimesh objects, link frames)."""
    from crosshand.robots.procedural.geometry import (capsule_mesh, mass_properties, point_mass_properties,
                                            rounded_hull_mesh)

    spec.validate()
    palm_mesh = rounded_hull_mesh(np.asarray(spec.palm.points, float), spec.palm.radius)
    links = [_link(PALM_LINK, mass_properties(palm_mesh, spec.density), palm_mesh)]
    joints: list[Joint] = []
    meshes = {PALM_LINK: palm_mesh}
    tiny = point_mass_properties()

    for f in spec.fingers:
        parent = PALM_LINK
        xyz, rpy = np.asarray(f.base_xyz, float), np.asarray(f.base_rpy, float)
        for k, seg in enumerate(f.segments):
            for i, js in enumerate(seg.joints):
                final = i == len(seg.joints) - 1
                child = seg.name if final else f"{seg.name}_{js.kind}_link"
                if not final:
                    links.append(_link(child, tiny))
                mim = Mimic(js.mimic_of, js.mimic_multiplier) if js.mimic_of else None
                joints.append(Joint(js.name, "revolute", parent, child, xyz, rpy, np.asarray(js.axis, float),
                                    js.lower, js.upper, spec.joint_effort, spec.joint_velocity, mim))
                parent, xyz, rpy = child, np.zeros(3), np.zeros(3)
            mesh = capsule_mesh(seg.length, seg.breadth, seg.depth, seg.taper, tip=k == len(f.segments) - 1)
            links.append(_link(seg.name, mass_properties(mesh, spec.density), mesh))
            meshes[seg.name] = mesh
            xyz = np.array([0.0, 0.0, seg.length])
        tip = f"{f.name}_tip"
        links.append(_link(tip, tiny))
        joints.append(Joint(f"{f.name}_tip_joint", "fixed", parent, tip, xyz, np.zeros(3)))

    model = UrdfModel(spec.name, links, joints)
    model.validate()
    return BuiltHand(model, meshes)
