"""A hand as a headless SAPIEN 3 articulation: PhysX only (no render system, no visual shapes,
no Vulkan needed), PD joint drives, a driven 6-DoF wrist, typed state save/restore.

    scene = create_headless_scene(timestep=1 / 240)
    sh = SapienHand(scene, get_hand("ability"))
    sh.set_wrist_target(pose7); sh.set_joint_target(q); scene.step()
    sh.link_poses(); sh.link_velocities(); sh.apply_link_force_torque(f, tau)

The wrist: a fixed anchor link at the world origin, then six virtual joints (prismatic x, y, z,
revolute yaw about z, pitch about y, roll about x: R = Rz Ry Rx, the URDF rpy order) whose last
child is the URDF root placed at the wrist mount. Why joints and not a kinematic root: PhysX
cannot make an articulation root kinematic, and teleporting the root each step gives link
velocities that do not match the motion; driven joints move the hand with physically consistent
velocities (what the MPM coupling reads every substep), let contact forces push back on the wrist
through finite PD gains (an arm is not infinitely stiff), and keep every link a normal dynamic
body that takes external forces. The price is a gimbal singularity at pitch = +-90 deg (palm
vertical); the primitives stay near pitch 0. Gravity is off for the hand by default: the arm's
controller compensates it on the real robot, and a sagging PD wrist would bias every pose.

Mimic joints become PhysX fixed tendons (q_f - m q_l = offset, stiff spring) when the follower
hangs below the leader or beside it (the Ability fingers), otherwise the follower's drive tracks
m * target + offset.

Inertia (`description.inertia`): "urdf" uses the file's values, "recompute" replaces every link's
by that of a solid box of the URDF mass filling the bounding box of the link's collision
geometry (I = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2), COM at the box centre), "auto" (default)
recomputes only the links whose URDF inertia is not physical: not positive definite or principal
moments that break the triangle inequality I1 + I2 >= I3 — which PhysX rejects or turns into
jitter. Both the Ability (palm: 0.00027 + 0.00101 < 0.00140) and the Allegro (13 links) have such
inertias. Links without mass or geometry get MIN_MASS and a small cube inertia.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Optional

import numpy as np

from crosshand.core.errors import AssetError
from crosshand.core.frames import matrix_to_pose, pose_to_matrix

from crosshand.robots.convex import CollisionShape, link_collision_shapes
from crosshand.robots.geometry import geometry_mesh, link_geometries

if TYPE_CHECKING:
    import sapien

    from crosshand.robots.hand import Hand

WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_yaw", "wrist_pitch", "wrist_roll")
_WRIST_AXES = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0))
MIN_MASS = 1e-3  # kg, for links with no mass in the URDF
MIN_INERTIA = 1e-9  # kg m^2


def create_headless_scene(timestep: float = 1 / 240, gravity=(0.0, 0.0, -9.81)) -> "sapien.Scene":
    """A SAPIEN scene with the PhysX CPU system only (no renderer, works without a GPU/Vulkan)."""
    import sapien

    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    scene.set_timestep(timestep)
    scene.physx_system.config.gravity = np.asarray(gravity, dtype=np.float32)
    return scene


@dataclass
class SapienHandConfig:
    convex: str = "coacd"  # coacd | hull: how mesh collision geometry becomes convex shapes
    gravity: bool = False  # hand links feel gravity (off: the arm compensates it)
    self_collision: bool = False  # hand links collide with each other (URDF shapes often overlap at rest)
    static_friction: float = 1.0
    dynamic_friction: float = 0.8
    restitution: float = 0.0
    virtual_link_mass: float = 0.05  # kg, each of the 5 links of the virtual wrist chain
    virtual_link_inertia: float = 1e-5  # kg m^2
    prismatic_range: float = 10.0  # m, |x|, |y|, |z| of the wrist
    tendon_stiffness: float = 1e5  # N m / rad, mimic coupling
    tendon_damping: float = 10.0


@dataclass
class ArticulationState:
    """Everything needed to put the articulation back exactly: positions, velocities, drive
    targets of the six wrist joints and of every hand joint (mimic followers included, in
    `joint_names` order), and the root (anchor) pose."""
    wrist_q: np.ndarray  # [6] x, y, z (m), yaw, pitch, roll (rad)
    wrist_qd: np.ndarray  # [6]
    wrist_target: np.ndarray  # [6]
    wrist_target_vel: np.ndarray  # [6]
    joint_q: np.ndarray  # [n] rad or m
    joint_qd: np.ndarray  # [n]
    joint_target: np.ndarray  # [n]
    joint_target_vel: np.ndarray  # [n]
    root_pose: np.ndarray  # [7] pos + quat wxyz
    joint_names: list[str] = field(default_factory=list)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_arrays(cls, d: dict) -> "ArticulationState":
        kw = {f.name: np.asarray(d[f.name], dtype=np.float64) for f in fields(cls) if f.name != "joint_names"}
        return cls(**kw, joint_names=[str(s) for s in d["joint_names"]])


def _axis_frame(axis) -> np.ndarray:
    """A frame whose x axis is `axis` (PhysX joints move along/about their frame's x axis)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    ref = np.array([0.0, 0.0, 1.0]) if abs(a[0]) > 0.9 else np.array([1.0, 0.0, 0.0])
    b = np.cross(a, ref)
    b /= np.linalg.norm(b)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = a, b, np.cross(a, b)
    return T


def _pose(T: np.ndarray) -> "sapien.Pose":
    import sapien

    p, q = matrix_to_pose(T)
    return sapien.Pose(p.astype(np.float32), q.astype(np.float32))


def _pose_matrix(pose) -> np.ndarray:
    return pose_to_matrix(np.asarray(pose.p, float), np.asarray(pose.q, float))


def inertia_is_physical(I: np.ndarray, mass: float) -> bool:
    w = np.linalg.eigvalsh(0.5 * (I + I.T))
    return bool(mass > 0 and w.min() > 0 and w[0] + w[1] >= w[2] * (1 - 1e-6))


def box_inertia(mass: float, extents: np.ndarray) -> np.ndarray:
    a, b, c = np.maximum(extents, 1e-4)
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def link_mass_properties(hand: "Hand", link_name: str) -> tuple[float, np.ndarray, np.ndarray, str]:
    """(mass, COM frame [4,4] in the link frame, principal moments [3], "urdf"|"recomputed"|"default")."""
    link = hand.urdf.links[link_name]
    policy = hand.description.inertia
    inertial = link.inertial
    mass = inertial.mass if inertial is not None and inertial.mass > 0 else 0.0
    if inertial is not None and policy != "recompute" and (policy == "urdf" or inertia_is_physical(inertial.inertia, mass)):
        w, V = np.linalg.eigh(0.5 * (inertial.inertia + inertial.inertia.T))
        if np.linalg.det(V) < 0:
            V[:, 0] *= -1
        frame = inertial.origin.copy()
        frame[:3, :3] = inertial.origin[:3, :3] @ V
        return max(mass, MIN_MASS), frame, np.maximum(w, MIN_INERTIA), "urdf"
    geoms = link_geometries(link, "collision") or link_geometries(link, "visual")
    mass = max(mass, MIN_MASS)
    if not geoms:
        return mass, np.eye(4), np.full(3, max(MIN_INERTIA, box_inertia(mass, np.full(3, 0.01))[0])), "default"
    verts = np.concatenate([geometry_mesh(g).vertices for g in geoms])
    lo, hi = verts.min(0), verts.max(0)
    frame = np.eye(4)
    frame[:3, 3] = 0.5 * (lo + hi)
    return mass, frame, np.maximum(box_inertia(mass, hi - lo), MIN_INERTIA), "recomputed"


def _wrist_coords(T: np.ndarray, near: Optional[np.ndarray] = None) -> np.ndarray:
    """Wrist pose [4,4] -> (x, y, z, yaw, pitch, roll) with R = Rz(yaw) Ry(pitch) Rx(roll);
    yaw and roll are unwrapped by 2 pi to lie nearest `near` so targets never jump a turn."""
    R = T[:3, :3]
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    out = np.array([T[0, 3], T[1, 3], T[2, 3], yaw, pitch, roll])
    if near is not None:
        for i in (3, 5):
            out[i] += 2 * np.pi * np.round((near[i] - out[i]) / (2 * np.pi))
    return out


def wrist_coords_to_matrix(c: np.ndarray) -> np.ndarray:
    x, y, z, yaw, pitch, roll = c
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    T = np.eye(4)
    T[:3, :3] = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                          [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                          [-sp, cp * sr, cp * cr]])
    T[:3, 3] = (x, y, z)
    return T


def _as_matrix(pose) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape == (4, 4):
        return pose
    if pose.shape == (7,):
        return pose_to_matrix(pose[:3], pose[3:])
    raise ValueError(f"wrist pose must be [7] (pos + quat wxyz) or [4, 4], got {pose.shape}")


class SapienHand:
    def __init__(self, scene: "sapien.Scene", hand: "Hand", config: Optional[SapienHandConfig] = None,
                 root_pose: Optional[np.ndarray] = None):
        import sapien

        self.scene, self.hand, self.config = scene, hand, config or SapienHandConfig()
        cfg = self.config
        self.material = sapien.physx.PhysxMaterial(cfg.static_friction, cfg.dynamic_friction, cfg.restitution)
        self.mass_sources: dict[str, str] = {}
        entities, comps = [], {}

        def new_link(name: str, parent):
            ent = sapien.Entity()
            comp = sapien.physx.PhysxArticulationLinkComponent(parent)
            comp.name = name
            ent.name = name
            entities.append((ent, comp))
            comps[name] = comp
            return comp

        def set_joint(comp, name, jtype, pose_in_parent, pose_in_child, limits=None):
            comp.joint.name = name
            comp.joint.type = jtype
            comp.joint.pose_in_parent = _pose(pose_in_parent)
            comp.joint.pose_in_child = _pose(pose_in_child)
            if limits is not None:
                comp.joint.limit = np.asarray([limits], dtype=np.float32)

        # Virtual wrist chain: anchor (fixed to the world) -> x -> y -> z -> yaw -> pitch -> (roll) hand root.
        anchor = new_link("wrist_anchor", None)
        set_joint(anchor, "", "fixed", np.eye(4), np.eye(4))
        parent = anchor
        virtual = [anchor]
        r = cfg.prismatic_range
        wrist_limits = [(-r, r)] * 3 + [(-4 * np.pi, 4 * np.pi), (-np.pi, np.pi), (-4 * np.pi, 4 * np.pi)]
        for k, (jname, axis) in enumerate(zip(WRIST_JOINTS[:5], _WRIST_AXES[:5])):
            comp = new_link(f"{jname}_link", parent)
            A = _axis_frame(axis)
            set_joint(comp, jname, "prismatic" if k < 3 else "revolute_unwrapped", A, A, wrist_limits[k])
            virtual.append(comp)
            parent = comp
        for comp in virtual:
            comp.mass = cfg.virtual_link_mass
            comp.inertia = np.full(3, cfg.virtual_link_inertia, dtype=np.float32)
            comp.cmass_local_pose = sapien.Pose()
            comp.disable_gravity = True

        urdf = hand.urdf
        ignore_bits = self._self_collision_bits() if cfg.self_collision else {}
        for name in hand.link_names:
            groups = [1, 1, ignore_bits.get(name, 0) if cfg.self_collision else (1 << 30), 0]
            j = urdf.parent_joint(name)
            comp = new_link(name, parent if j is None else comps[j.parent])
            if j is None:  # the URDF root rides on the roll joint: T_pitch_root = Rx(roll) @ T_wrist_root
                A = _axis_frame((1, 0, 0))  # parent @ J_p M_x(q) J_c^-1 = parent @ Rx(q) T_wrist_root
                set_joint(comp, WRIST_JOINTS[5], "revolute_unwrapped", A,
                          np.linalg.inv(hand.T_wrist_root) @ A, wrist_limits[5])
            elif j.type == "fixed":
                set_joint(comp, j.name, "fixed", j.origin, np.eye(4))
            else:
                A = _axis_frame(j.axis)
                jtype = {"revolute": "revolute_unwrapped", "continuous": "revolute", "prismatic": "prismatic"}[j.type]
                lim = (-np.inf, np.inf) if j.type == "continuous" else (j.lower, j.upper)
                set_joint(comp, j.name, jtype, j.origin @ A, A, lim)
            for shape in link_collision_shapes(urdf.links[name], cfg.convex):
                s = self._physx_shape(shape, name)
                s.set_collision_groups(groups)
                comp.attach(s)
            mass, com, moments, source = link_mass_properties(hand, name)
            self.mass_sources[name] = source
            comp.mass = mass
            comp.cmass_local_pose = _pose(com)
            comp.inertia = moments.astype(np.float32)
            comp.disable_gravity = not cfg.gravity
        for ent, comp in entities:
            ent.add_component(comp)
        entities[0][0].pose = _pose(np.eye(4) if root_pose is None else _as_matrix(root_pose))
        for ent, _ in entities:
            scene.add_entity(ent)
        self.articulation = anchor.articulation
        self.links = comps
        self._index_joints()
        self._setup_drives_and_mimic()
        self.set_qpos(hand.rest_q)

    def _self_collision_bits(self) -> dict[str, int]:
        """Collision-group bits (PhysX/SAPIEN group 2: shapes sharing a bit never collide) that
        filter each link against its nearest ancestor *with collision shapes* when geometry-free
        links sit in between (two-axis joints of generated hands, fixed frames): PhysX filters
        only direct parent-child pairs, and such grandparent pairs touch at the joint."""
        urdf, bits, nxt = self.hand.urdf, {}, 0
        has_shapes = {n: bool(urdf.links[n].collisions) for n in self.hand.link_names}
        for name in self.hand.link_names:
            j = urdf.parent_joint(name)
            if not has_shapes[name] or j is None:
                continue
            anc = j.parent
            while not has_shapes[anc] and urdf.parent_joint(anc) is not None:
                anc = urdf.parent_joint(anc).parent
            if anc == j.parent or not has_shapes[anc]:
                continue  # direct parent: PhysX filters it already
            if nxt == 30:
                raise AssetError(f"hand {self.hand.uid}: more than 30 link pairs need self-collision "
                                 f"filtering; build with self_collision=False")
            bits[name] = bits.get(name, 0) | (1 << nxt)
            bits[anc] = bits.get(anc, 0) | (1 << nxt)
            nxt += 1
        return bits

    def _physx_shape(self, shape: CollisionShape, link: str):
        import sapien

        px = sapien.physx
        # PhysX cylinders and capsules lie along their x axis; URDF ones along z: rotate z -> x.
        z_to_x = _axis_frame((0, 0, 1))
        if shape.kind == "box":
            s, T = px.PhysxCollisionShapeBox(half_size=(shape.size / 2).astype(np.float32), material=self.material), shape.pose
        elif shape.kind == "sphere":
            s, T = px.PhysxCollisionShapeSphere(radius=float(shape.size[0]), material=self.material), shape.pose
        elif shape.kind == "cylinder":
            s = px.PhysxCollisionShapeCylinder(radius=float(shape.size[0]), half_length=float(shape.size[1] / 2), material=self.material)
            T = shape.pose @ z_to_x
        elif shape.kind == "capsule":
            s = px.PhysxCollisionShapeCapsule(radius=float(shape.size[0]), half_length=float(shape.size[1] / 2), material=self.material)
            T = shape.pose @ z_to_x
        elif shape.kind == "convex":
            try:
                s = px.PhysxCollisionShapeConvexMesh(shape.part.vertices.astype(np.float32), np.ones(3, np.float32), self.material)
            except RuntimeError as e:
                raise AssetError(f"hand {self.hand.uid}: link {link!r}: PhysX could not cook a convex part "
                                 f"({len(shape.part.vertices)} vertices): {e}") from None
            T = shape.pose
        else:
            raise AssetError(f"hand {self.hand.uid}: link {link!r}: unsupported collision shape {shape.kind!r}")
        s.local_pose = _pose(T)
        return s

    def _index_joints(self) -> None:
        active = self.articulation.get_active_joints()
        names = [j.name for j in active]
        self._active = active
        self.wrist_index = np.array([names.index(n) for n in WRIST_JOINTS])
        self.joint_names = [n for n in names if n not in WRIST_JOINTS]  # hand joints, PhysX order
        self.joint_index = np.array([names.index(n) for n in self.joint_names])
        self.actuated_index = np.array([names.index(n) for n in self.hand.joint_names])  # [dof] into qpos
        self.link_order = [self.links[n] for n in self.hand.link_names]

    def _setup_drives_and_mimic(self) -> None:
        hand, cfg, pd = self.hand, self.config, self.hand.description.pd
        for k, n in enumerate(WRIST_JOINTS):
            g = pd.wrist_linear if k < 3 else pd.wrist_angular
            self._active[self.wrist_index[k]].set_drive_properties(g.stiffness, g.damping, g.force_limit)
        for n in hand.joint_names:
            g = pd.gains(n)
            self.articulation.find_joint_by_name(n).set_drive_properties(g.stiffness, g.damping, g.force_limit)
        self.driven_followers = []  # mimic joints without a tendon: tracked through their drive
        for m in hand.mimic:
            fj, lj = self.articulation.find_joint_by_name(m.follower), self.articulation.find_joint_by_name(m.leader)
            urdf_f = hand.urdf.joints[m.follower]
            fj.set_drive_properties(0.0, urdf_f.damping)
            if fj.parent_link == lj.child_link and fj.parent_link.parent is not None:
                chain = [fj.parent_link.parent, fj.parent_link, fj.child_link]
            elif fj.parent_link == lj.parent_link:
                chain = [fj.parent_link, lj.child_link, fj.child_link]
            else:
                chain = None
            if chain is None:
                g = pd.gains(m.leader)
                fj.set_drive_properties(g.stiffness, g.damping, g.force_limit)
                self.driven_followers.append(m)
                continue
            # Tendon length sum_i c_i q_i over the chain's incoming joints: q_f - m q_l; rest = offset.
            self.articulation.create_fixed_tendon(chain, [0.0, -m.multiplier, 1.0], [0.0, -1.0 / m.multiplier, 1.0],
                                                  rest_length=m.offset, stiffness=cfg.tendon_stiffness,
                                                  damping=cfg.tendon_damping)

    # ---- commands -------------------------------------------------------------------------
    def set_joint_target(self, q: np.ndarray, qd: Optional[np.ndarray] = None) -> None:
        """PD targets of the actuated joints [dof] (clipped to the effective limits)."""
        q = self.hand.clip(np.asarray(q, dtype=np.float64))
        for i, v in zip(self.actuated_index, q):
            self._active[i].set_drive_target(float(v))
        if qd is not None:
            for i, v in zip(self.actuated_index, np.asarray(qd, float)):
                self._active[i].set_drive_velocity_target(float(v))
        full = self.hand.full_joint_values(q)
        for m in self.driven_followers:
            self.articulation.find_joint_by_name(m.follower).set_drive_target(float(full[m.follower]))

    def set_wrist_target(self, pose, velocity: Optional[np.ndarray] = None) -> None:
        """Wrist target pose ([7] or [4,4]); optional velocity target in wrist coordinates [6]."""
        c = _wrist_coords(_as_matrix(pose), near=self.articulation.get_qpos()[self.wrist_index])
        for i, v in zip(self.wrist_index, c):
            self._active[i].set_drive_target(float(v))
        if velocity is not None:
            for i, v in zip(self.wrist_index, np.asarray(velocity, float)):
                self._active[i].set_drive_velocity_target(float(v))

    def set_qpos(self, q: np.ndarray, wrist=None) -> None:
        """Teleport: joints to q [dof] (followers by their mimic rule), wrist to `wrist`, zero
        velocities, drive targets equal to the new positions."""
        full = self.hand.full_joint_values(self.hand.clip(np.asarray(q, dtype=np.float64)))
        qpos = np.zeros(self.articulation.dof)
        qpos[self.wrist_index] = _wrist_coords(np.eye(4) if wrist is None else _as_matrix(wrist))
        for n, i in zip(self.joint_names, self.joint_index):
            qpos[i] = full[n]
        self.articulation.set_qpos(qpos.astype(np.float32))
        self.articulation.set_qvel(np.zeros(self.articulation.dof, np.float32))
        for i, v in enumerate(qpos):
            self._active[i].set_drive_target(float(v))
            self._active[i].set_drive_velocity_target(0.0)

    # ---- measurements ---------------------------------------------------------------------
    def joint_q(self) -> np.ndarray:
        """Measured actuated joint positions [dof]."""
        return self.articulation.get_qpos()[self.actuated_index].astype(np.float64)

    def full_joint_q(self) -> dict[str, float]:
        qpos = self.articulation.get_qpos()
        return {n: float(qpos[i]) for n, i in zip(self.joint_names, self.joint_index)}

    def wrist_pose(self) -> np.ndarray:
        """Measured wrist pose [4,4] (from the virtual joints)."""
        return wrist_coords_to_matrix(self.articulation.get_qpos()[self.wrist_index].astype(np.float64))

    def link_poses(self) -> np.ndarray:
        """World poses of hand.link_names: [L, 4, 4] (link frames, not COM frames)."""
        return np.stack([_pose_matrix(c.entity_pose) for c in self.link_order])

    def link_com_positions(self) -> np.ndarray:
        """World centre-of-mass positions [L, 3] (where apply_link_force_torque applies forces)."""
        return np.stack([(_pose_matrix(c.entity_pose) @ _pose_matrix(c.cmass_local_pose))[:3, 3] for c in self.link_order])

    def link_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear velocity of each link's COM [L, 3], angular velocity [L, 3]), world frame.
        Velocity of a point x on link l: v_l + w_l x (x - com_l)."""
        return (np.stack([np.asarray(c.linear_velocity, float) for c in self.link_order]),
                np.stack([np.asarray(c.angular_velocity, float) for c in self.link_order]))

    def apply_link_force_torque(self, forces: np.ndarray, torques: np.ndarray, mode: str = "force") -> None:
        """Add world forces [L, 3] at each link's COM and torques [L, 3] about it for the next step
        (mode "impulse" for impulses, e.g. summed MPM grid reactions over one physics step)."""
        f32, t32 = np.asarray(forces, np.float32), np.asarray(torques, np.float32)
        # one vectorised test instead of two per link: most links touch nothing in most steps
        for i in np.flatnonzero(np.any(f32 != 0, axis=1) | np.any(t32 != 0, axis=1)):
            self.link_order[i].add_force_torque(f32[i], t32[i], mode)

    # ---- state ----------------------------------------------------------------------------
    def get_state(self) -> ArticulationState:
        a = self.articulation
        qpos, qvel = a.get_qpos().astype(np.float64), a.get_qvel().astype(np.float64)
        tgt = np.array([float(np.asarray(j.get_drive_target()).reshape(-1)[0]) for j in self._active])
        vtg = np.array([float(np.asarray(j.get_drive_velocity_target()).reshape(-1)[0]) for j in self._active])
        p, q = matrix_to_pose(_pose_matrix(a.get_root_pose()))
        w, h = self.wrist_index, self.joint_index
        return ArticulationState(qpos[w], qvel[w], tgt[w], vtg[w], qpos[h], qvel[h], tgt[h], vtg[h],
                                 np.concatenate([p, q]), list(self.joint_names))

    def set_state(self, s: ArticulationState) -> None:
        if list(s.joint_names) != self.joint_names:
            raise ValueError(f"state is for joints {s.joint_names}, this articulation has {self.joint_names}")
        a = self.articulation
        qpos, qvel = np.zeros(a.dof), np.zeros(a.dof)
        tgt, vtg = np.zeros(a.dof), np.zeros(a.dof)
        for arr, wv, hv in ((qpos, s.wrist_q, s.joint_q), (qvel, s.wrist_qd, s.joint_qd),
                            (tgt, s.wrist_target, s.joint_target), (vtg, s.wrist_target_vel, s.joint_target_vel)):
            arr[self.wrist_index], arr[self.joint_index] = wv, hv
        a.set_root_pose(_pose(pose_to_matrix(s.root_pose[:3], s.root_pose[3:])))
        a.set_qpos(qpos.astype(np.float32))
        a.set_qvel(qvel.astype(np.float32))
        for j, t, v in zip(self._active, tgt, vtg):
            j.set_drive_target(float(t))
            j.set_drive_velocity_target(float(v))
