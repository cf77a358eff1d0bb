"""A generated hand's HandDescription: the same contract the robot hands' YAML files fill in.

Joint limits are not repeated here (the core reads them from the URDF). Fingers carry the
semantics the core derives primitive maps from: actuated joints proximal -> distal, the abduction
subset as `spread_joints`, the fingertip site link, and which finger is the thumb.
"""
from __future__ import annotations

import math
from pathlib import Path

from crosshand.robots.description import Finger, HandDescription, PDConfig, WristMount
from crosshand.robots.procedural.build import PALM_LINK, finger_semantics
from crosshand.robots.procedural.spec import HandSpec

# Generated hand frames have +x volar (palm normal), +z distal. The project's wrist convention
# (robots/description.py): with the identity wrist pose the palm faces -z and the fingers point +x,
# i.e. base x -> wrist -z, base z -> wrist +x, base y -> wrist +y: a +90 deg rotation about y.
WRIST_MOUNT_QUAT = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]


def describe_generated(uid: str, source: str, spec: HandSpec, urdf: Path, pd: PDConfig) -> HandDescription:
    fingers = {}
    joints: list[str] = []
    for sem in finger_semantics(spec):
        fingers[sem.name] = Finger(joints=list(sem.joints), tip_link=sem.tip_link, is_thumb=sem.is_thumb,
                                   spread_joints=list(sem.abd_joints))
        joints += sem.joints
    desc = HandDescription(
        uid=uid, urdf=str(urdf), source=source, dof=len(joints), joints=joints, base_link=PALM_LINK,
        wrist_mount=WristMount(pos=[0.0, 0.0, 0.0], quat=list(WRIST_MOUNT_QUAT)), pd=pd, fingers=fingers,
        inertia="urdf")  # masses and inertias come from the meshes at the stated density: exact
    desc.validate()
    return desc
