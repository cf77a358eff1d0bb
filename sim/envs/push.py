"""Box pushing: a rigid box on the table in SAPIEN (PhysX), pushed by the hand. No MPM.

Object particles: `n_object_particles` points on the box surface, sampled once per env (uniform
surface samples, then farthest point sampling, seeded by `box_particle_seed`) in the box frame and
moved with the box pose, so particle i is the same material point in every frame.
Contact flags: a link touches the box when PhysX reports a contact pair between them with a
non-zero impulse in the last physics step of the control step.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.core.frames import pose_to_matrix, quat_to_matrix
from crosshand.sim.envs.base import EnvState, RigidBodyState
from crosshand.sim.envs.config import PushConfig
from crosshand.sim.envs.hand_env import TABLE_CLEARANCE, HandEnv


def box_surface_points(size: np.ndarray, n: int, seed: int) -> np.ndarray:
    """[n, 3] points on the surface of a box of full extents `size` centred at the origin."""
    import fpsample
    import trimesh

    mesh = trimesh.creation.box(extents=size)
    cand, _ = trimesh.sample.sample_surface(mesh, max(16 * n, 512), seed=seed)
    idx = fpsample.fps_sampling(np.asarray(cand), n, start_idx=0)
    return np.asarray(cand)[idx].astype(np.float32)


FRONT_DEPTH = 0.03  # [m] the hand's front part, aimed at the box by the reset (see _start_wrist)


class PushEnv(HandEnv):
    task = "push"

    def __init__(self, config: PushConfig):
        import sapien

        super().__init__(config)
        self.config: PushConfig = config
        bc = config.box
        half = np.asarray(bc.size, float) / 2
        density = bc.mass / float(np.prod(bc.size))
        self.boxes = []
        self._box_materials = []  # one per scene: env.box.friction can differ per scene
        for scene in self.scenes:
            mat = sapien.physx.PhysxMaterial(bc.friction, bc.friction, 0.0)
            self._box_materials.append(mat)
            builder = scene.create_actor_builder()
            builder.add_box_collision(half_size=half.tolist(), material=mat, density=density)
            entity = builder.build(name="box")
            self.boxes.append(entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent))
        self.box_points = box_surface_points(np.asarray(bc.size, float), config.n_object_particles,
                                             config.box_particle_seed)  # [No, 3] box frame
        self._link_of = [{id(c): i for i, c in enumerate(sh.link_order)} for sh in self.hands]
        self._contact_now = np.zeros((self.B, len(self.link_names)), bool)

    def _env_param_table(self):
        """Besides the table: the box's mass [kg] (inertia scaled with it, a uniform box) and its
        Coulomb friction (box <-> table and box <-> hand; PhysX averages the two materials)."""
        table = super()._env_param_table()
        size = np.asarray(self.config.box.size, float)

        def set_mass(b: int, m: float) -> None:
            if not m > 0:
                raise ConfigError(f"env.box.mass must be > 0 [kg], got {m}")
            self.boxes[b].set_mass(float(m))
            self.boxes[b].set_inertia((m / 12.0 * np.array([size[1] ** 2 + size[2] ** 2, size[0] ** 2 + size[2] ** 2,
                                                            size[0] ** 2 + size[1] ** 2])).astype(np.float32))

        def set_friction(b: int, mu: float) -> None:
            if not mu >= 0:
                raise ConfigError(f"env.box.friction must be >= 0, got {mu}")
            self._box_materials[b].static_friction = float(mu)
            self._box_materials[b].dynamic_friction = float(mu)

        table["env.box.mass"] = (lambda b: float(self.boxes[b].mass), set_mass)
        table["env.box.friction"] = (lambda b: float(self._box_materials[b].static_friction), set_friction)
        return table

    def start_q(self) -> np.ndarray:
        """The Push primitive's start pose (e.g. a tucked thumb) where the hand has one: the reset
        aims that hand at the box (the human's rest thumb hangs 6 cm below its fingers)."""
        push = self.hand.primitives().get("Push")
        return self.hand.rest_q if push is None else push.q0

    # ---- objects -----------------------------------------------------------------------------
    def _reset_objects(self, rngs: list[np.random.Generator]) -> None:
        import sapien

        bc = self.config.box
        for b, rng in enumerate(rngs):
            yaw = float(rng.uniform(*bc.yaw_range))
            xy = np.asarray(bc.position, float) + (rng.uniform(-1, 1, 2) * bc.position_jitter if bc.position_jitter > 0 else 0.0)
            q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            self.boxes[b].entity.set_pose(sapien.Pose([float(xy[0]), float(xy[1]), bc.size[2] / 2], q.astype(np.float32)))
            self.boxes[b].set_linear_velocity(np.zeros(3))
            self.boxes[b].set_angular_velocity(np.zeros(3))
        self._contact_now[:] = False

    def _start_wrist(self, b: int, rng: np.random.Generator) -> np.ndarray:
        """The start-pose hand behind the box along -x, aimed by its front part (the particles within
        FRONT_DEPTH of its front-most point: the fingers of a hand pointing +x): the front-most
        point wrist_start x behind the box's -x face at the box's yaw, the front part centred on
        the box in y (+ wrist_start y) and its lowest particle wrist_start z above the table,
        the whole hand never closer than TABLE_CLEARANCE to it. Why not the whole hand's bounding
        box: a hand whose lowest part is not its front (Shadow's forearm, the human wrist, an
        outstretched thumb) held its fingers over the box or beside it, and random pushes went
        past (measured with the bounding box: 0 of 8 Shadow and 1 of 8 Ability pushes touched)."""
        cfg = self.config
        q = self.start_quaternion()
        X = self.start_particles(q)
        front = X[X[:, 0] >= X[:, 0].max() - FRONT_DEPTH]
        jit = rng.uniform(-1, 1, 2) * cfg.wrist_start_jitter if cfg.wrist_start_jitter > 0 else np.zeros(2)
        pose = self.boxes[b].entity.pose
        c, qb = np.asarray(pose.p, float), np.asarray(pose.q, float)
        yaw = 2.0 * np.arctan2(qb[3], qb[0])  # the box only turns about z
        half = np.asarray(cfg.box.size, float) / 2
        face = c[0] - (half[0] * abs(np.cos(yaw)) + half[1] * abs(np.sin(yaw)))  # support along -x
        shift = np.array([face - cfg.wrist_start[0] + jit[0] - X[:, 0].max(),
                          c[1] + cfg.wrist_start[1] + jit[1] - (front[:, 1].min() + front[:, 1].max()) / 2,
                          max(cfg.wrist_start[2] - front[:, 2].min(), TABLE_CLEARANCE - X[:, 2].min())])
        return np.concatenate([shift, q])

    def _physics_step(self, last: bool) -> None:
        for scene in self.scenes:
            scene.step()
        if last:
            self._contact_now = self._box_contacts()

    def _box_contacts(self) -> np.ndarray:
        out = np.zeros((self.B, len(self.link_names)), bool)
        for b, scene in enumerate(self.scenes):
            box = self.boxes[b]
            links = self._link_of[b]
            for c in scene.get_contacts():
                a, d = c.bodies
                other = d if a is box else a if d is box else None
                if other is None or id(other) not in links:
                    continue
                if any(np.any(np.asarray(p.impulse) != 0) for p in c.points):
                    out[b, links[id(other)]] = True
        return out

    def _contact_flags(self) -> np.ndarray:
        return self._contact_now.copy()

    def box_state(self) -> RigidBodyState:
        pose = np.stack([np.concatenate([np.asarray(bx.entity.pose.p, float), np.asarray(bx.entity.pose.q, float)])
                         for bx in self.boxes])
        return RigidBodyState(pose, np.stack([np.asarray(bx.linear_velocity, float) for bx in self.boxes]),
                              np.stack([np.asarray(bx.angular_velocity, float) for bx in self.boxes]))

    def _object_particles(self) -> np.ndarray:
        pose = self.box_state().pose
        R = quat_to_matrix(pose[:, 3:])  # [B, 3, 3]
        return np.einsum("bij,nj->bni", R, self.box_points.astype(np.float64)) + pose[:, None, :3]

    def _get_object_state(self) -> dict[str, Any]:
        return {"box": self.box_state(), "object_points": self.box_points.copy()}

    def _set_object_state(self, state: EnvState) -> None:
        import sapien

        if state.box is None:
            raise SchemaError("set_state: a push state needs `box`")
        if state.object_points.shape != self.box_points.shape:
            raise SchemaError(f"set_state: object_points has shape {state.object_points.shape}, this env's box "
                              f"particles are {self.box_points.shape}")
        for b, bx in enumerate(self.boxes):
            p = state.box.pose[b]
            bx.entity.set_pose(sapien.Pose(p[:3].astype(np.float32), p[3:].astype(np.float32)))
            bx.set_linear_velocity(state.box.linear_velocity[b].astype(np.float32))
            bx.set_angular_velocity(state.box.angular_velocity[b].astype(np.float32))
        self.box_points = np.asarray(state.object_points, np.float32).copy()
        self._contact_now = np.asarray(state.contact, bool).copy()

    def box_pose(self) -> np.ndarray:
        """[B, 7] box poses now (xyz + wxyz); the box's full extents are config.box.size."""
        return self.box_state().pose

    def box_surface_points(self, b: int, spacing: float) -> np.ndarray:
        """[n, 3] world points covering scene b's box surface on a grid of about `spacing` [m]
        (what a camera could see of it; not the observed particles, no correspondence)."""
        size = np.asarray(self.config.box.size, float)
        pts = []
        for d in range(3):
            u, v = [k for k in range(3) if k != d]
            nu, nv = (max(2, int(np.ceil(size[k] / spacing)) + 1) for k in (u, v))
            gu, gv = np.meshgrid(np.linspace(-size[u] / 2, size[u] / 2, nu), np.linspace(-size[v] / 2, size[v] / 2, nv),
                                 indexing="ij")
            for side in (-1.0, 1.0):
                p = np.zeros((gu.size, 3))
                p[:, u], p[:, v], p[:, d] = gu.ravel(), gv.ravel(), side * size[d] / 2
                pts.append(p)
        P = np.unique(np.round(np.concatenate(pts), 12), axis=0)
        T = self.box_pose_matrix()[b]
        return P @ T[:3, :3].T + T[:3, 3]

    def box_pose_matrix(self) -> np.ndarray:
        """[B, 4, 4] box poses now."""
        pose = self.box_state().pose
        return pose_to_matrix(pose[:, :3], pose[:, 3:])
