"""The collider effect: S rigid shapes per scene that the material cannot enter.

Grid stage (`apply_grid`, after the forces): at every node within the contact layer of a shape
(phi < skin), the node velocity relative to the shape's rigid velocity v_c = v + w x (x - p) loses
its approaching normal part and gets Coulomb friction (sticky: v = v_c); the momentum removed,
m (v_old - v_new), is the reaction impulse on the shape, accumulated per scene and shape together
with its moment (x - p) x m (v_old - v_new) about the shape's origin p.

Why a layer (skin, default dx / 2) and not only phi < 0: a collider thinner than a cell can sit
between two node planes and then no node is inside it; the material would flow through. Nodes lie
at most dx apart along any line, so the layer of half-thickness dx / 2 around any surface always
holds a node. The cost is that contact starts dx / 2 early (a contact gap of about one cell between
the material's particles and the surface, the usual MPM boundary thickness). Separating motion is
never held back (only approaching normal velocity is removed), except for sticky shapes.

Particle stage (`apply_particle`, the no-tunnelling guard): a particle that ends a substep inside a
shape (phi < 0) is put back on its surface, x -= phi n, and its velocity gets the same projection.

Shape kinds are fixed when the effect is built (only the kinds present are compiled, one code path
per kind, a run-time loop over the shapes); poses, twists, friction and active flags are run-time
data uploaded once per `solver.step` call (see motion.py).
"""
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional

import numpy as np

from crosshand.core.errors import ConfigError, StabilityError
from crosshand.sim import field_tree
from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.effects.colliders import motion as M
from crosshand.sim.effects.colliders.shapes import ShapeSpec, load_mesh_arrays
from crosshand.sim.params import ModelInfo, param
from crosshand.sim.sdf import primitives as prim
from crosshand.sim.sdf.rigid import quat_from_rotvec, quat_mul, quat_to_mat, slerp

KIND_IDS = {"plane": prim.PLANE, "box": prim.BOX, "sphere": prim.SPHERE, "capsule": prim.CAPSULE,
            "cylinder": prim.CYLINDER, "mesh": prim.MESH}
STICKY_MU = 1e30  # mu above this is treated as infinite (no slip)

@ti.func
def project_velocity(v, vc, n, mu):
    """Velocity after contact with a surface of outward normal n moving with velocity vc.

    Relative velocity vr = v - vc, normal part vn = vr . n. Approaching (vn < 0): remove vn n and
    apply Coulomb friction to the tangential part, |dvt| <= mu |vn| (static when it would reverse).
    Separating: unchanged. Sticky (mu = inf): v = vc whatever the direction (no-slip, adhesive).
    """
    out = v
    if mu > STICKY_MU:
        out = vc
    else:
        vr = v - vc
        vn = vr.dot(n)
        if vn < 0.0:
            vt = vr - vn * n
            vt_norm = vt.norm()
            if vt_norm <= -mu * vn:
                vt = ti.math.vec3(0.0, 0.0, 0.0)
            else:
                vt = vt * (1.0 + mu * vn / vt_norm)
            out = vc + vt
    return out


@Effect.register("colliders")
@dataclass
class Colliders(Effect):
    """Rigid collider shapes (analytic or mesh SDFs), moving, with friction and reaction readout.

    See README.md in this folder for conventions and the coupling recipe."""

    shapes: list[ShapeSpec] = field(default_factory=list)
    skin: Optional[float] = None      # contact layer [m]; None: dx / 2 (see module doc)
    max_cfl: float = 0.5              # refuse a shape point speed with v dt > max_cfl dx
    guard: bool = True                # particle-stage correction (no tunnelling); False: grid only
    # per-scene run-time factor on every shape's mu (diagnosis fits hand-object friction with it;
    # 0: frictionless, sticky stays sticky)
    friction_scale: float = param(1.0, "-", bounds=(0.0, 1e6), doc="factor on every shape's friction")

    STAGE: ClassVar[str] = "both"     # grid projection + particle-stage guard
    ORDER: ClassVar[int] = 100        # with the walls, after the forces

    @classmethod
    def example(cls) -> "Colliders":
        """A 2 cm box near the grid's lower corner (the contract tests' instance)."""
        return cls(shapes=[ShapeSpec(kind="box", half_extents=(0.01, 0.01, 0.01), position=(0.11, 0.11, 0.04))])

    def validate(self) -> None:
        super().validate()
        if not self.shapes:
            raise ConfigError("colliders: `shapes` is empty; a collider set needs at least one shape")
        names = []
        for i, s in enumerate(self.shapes):
            if isinstance(s, dict):  # built from Python with dicts
                self.shapes[i] = s = ShapeSpec(**s)
            s.validate(i)
            names.append(s.name or f"{s.kind}{i}")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"colliders: shape names must be unique, repeated: {dup}")
        if self.skin is not None and not (math.isfinite(self.skin) and self.skin >= 0):
            raise ConfigError(f"colliders.skin must be a length >= 0 [m], got {self.skin}")
        if not (0 < self.max_cfl <= 1.0):
            raise ConfigError(f"colliders.max_cfl must lie in (0, 1], got {self.max_cfl}")

    @property
    def names(self) -> list[str]:
        return [s.name or f"{s.kind}{i}" for i, s in enumerate(self.shapes)]

    # ---- build ---------------------------------------------------------------------------------
    def build(self, name: str, info: ModelInfo) -> None:
        from crosshand.sim.sdf.mesh_bake import bake_mesh_sdf
        from crosshand.sim.sdf.volumes import SDFVolumes

        super().build(name, info)
        self._dx = float(info.dx)
        self._skin = 0.5 * info.dx if self.skin is None else float(self.skin)
        S = len(self.shapes)
        self.n_shapes = S
        bakes, vol_of, radius = [], [], []
        for i, s in enumerate(self.shapes):
            if s.kind == "mesh":
                where = f"{name}.{s.label(i)}"
                v, f, label = load_mesh_arrays(s, where)
                spacing = s.spacing or 0.5 * info.dx
                # the bake's padding must cover the contact layer so the outside-the-box fallback
                # (a conservative lower bound) never reports contact that is not there
                pad = max(3.0 * spacing, self._skin + 2.0 * info.dx)
                bk = bake_mesh_sdf(v, f, spacing, pad, allow_open=s.allow_open, name=f"{label} ({where})")
                bakes.append(bk)
                vol_of.append(bk.key)
                # the mesh lies within max |vertex| of its origin, so beyond that plus the skin no
                # node can be in contact: a much tighter early-out than the padded bake box
                radius.append(float(np.linalg.norm(v, axis=1).max()))
            else:
                vol_of.append(None)
                radius.append(s.bounding_radius())
        self.volumes = SDFVolumes(bakes) if bakes else None
        self.bakes = bakes
        self._radius = np.array(radius)
        self._kinds_present = sorted({KIND_IDS[s.kind] for s in self.shapes})
        self._analytic_present = [k for k in self._kinds_present if k != prim.MESH]
        self._has_mesh = prim.MESH in self._kinds_present

        fields = field_tree.alloc()  # the engine's one field tree (crosshand.sim.field_tree)
        self.kind = fields.field(ti.i32, S)                           # shape kind id (crosshand.sim.sdf.primitives)
        self.prm_shape = fields.vector(4, ti.f32, S)                  # analytic sizes [m]
        self.vol_id = fields.field(ti.i32, S)                         # mesh: volume index in self.volumes
        self.bound = fields.field(ti.f32, S)                          # early-out radius about the origin [m]
        self.motion = fields.field(ti.f32, (info.batch, S, M.K))      # packed motion (motion.py layout)
        self.sweep = fields.vector(4, ti.f32, (info.batch, S))        # broad phase (MotionTable.swept_spheres)
        # groups: runs of consecutive shapes with the same `group` (a shape without one is alone)
        starts = [i for i in range(S) if i == 0 or self.shapes[i].group is None
                  or self.shapes[i].group != self.shapes[i - 1].group]
        self._group_starts = np.array(starts, np.int64)
        self.n_groups = len(starts)
        self.group_start = fields.field(ti.i32, self.n_groups + 1)
        field_tree.put(self.group_start, np.array(starts + [S], np.int32))
        self.group_sweep = fields.vector(4, ti.f32, (info.batch, self.n_groups))
        self.impulse = fields.vector(3, ti.f32, (info.batch, S))      # [N s]
        self.angular_impulse = fields.vector(3, ti.f32, (info.batch, S))  # [N m s] about the origin
        field_tree.put(self.kind, np.array([KIND_IDS[s.kind] for s in self.shapes], np.int32))
        field_tree.put(self.prm_shape, np.array([s.params() for s in self.shapes], np.float32))
        field_tree.put(self.vol_id, np.array([self.volumes.index(k) if k else 0 for k in vol_of], np.int32))
        field_tree.put(self.bound, np.minimum(self._radius + self._skin, 1e30).astype(np.float32))
        self._reset_runtime()

    def _reset_runtime(self) -> None:
        """Poses, twists, friction and flags from the shape specs; empty reaction window."""
        self.table = M.MotionTable(self.batch, np.array([s.position for s in self.shapes], float),
                                   np.array([s.quaternion for s in self.shapes], float),
                                   np.array([s.mu for s in self.shapes], float),
                                   np.array([s.active for s in self.shapes], bool), self.names, self.name)
        self._step_len = 0.0
        self._dirty = True
        self.reset_reaction()

    # what the compiled kernels and the allocated fields depend on; initial poses, friction and
    # flags are run-time data, so configs differing only in those share one compiled engine
    _STATIC_SHAPE_FIELDS: ClassVar[tuple[str, ...]] = (
        "kind", "name", "half_extents", "radius", "half_length", "mesh", "mesh_scale", "allow_open", "spacing", "group")

    def static_signature(self) -> tuple:
        shapes = tuple(tuple((f, repr(getattr(s, f))) for f in self._STATIC_SHAPE_FIELDS) for s in self.shapes)
        return (type(self).__module__, type(self).__qualname__, shapes, repr(self.skin), self.guard)

    def rebind(self, config: "Colliders", info: ModelInfo) -> None:
        """Reuse this built set for a new solver with the same static signature: take over the new
        config's initial poses, friction, flags and max_cfl; forget motion and reactions."""
        super().rebind(config, info)
        self.shapes = [dataclasses.replace(s) for s in config.shapes]
        self.max_cfl = config.max_cfl
        self._dx = float(info.dx)
        self._reset_runtime()

    # ---- host API: poses and motion --------------------------------------------------------------
    def set_pose(self, position: Any, quaternion: Any = (1.0, 0.0, 0.0, 0.0), shapes: Any = None,
                 scenes: Any = None) -> None:
        """Place shapes now (positions [.., 3] m, quaternions wxyz [.., 4]; broadcast over the
        selected scenes x shapes). Keeps the twist set by set_velocity (default zero)."""
        self.table.set_pose(position, quaternion, shapes, scenes)
        self._dirty = True

    def set_velocity(self, linear: Any, angular: Any = (0.0, 0.0, 0.0), shapes: Any = None,
                     scenes: Any = None) -> None:
        """Constant twist from the current pose: linear velocity of the origin [m/s] and angular
        velocity [rad/s], world frame. The pose integrates it during each step."""
        self.table.set_velocity(linear, angular, shapes, scenes)
        self._dirty = True

    def set_motion(self, end_position: Any, end_quaternion: Any, duration: float, start_position: Any = None,
                   start_quaternion: Any = None, shapes: Any = None, scenes: Any = None) -> None:
        """Move from the start pose (default: the current one) to the end pose over `duration` [s]
        of simulated time: lerp + slerp inside the kernels at every substep; the end pose is reached
        exactly when the window ends, and held after it. For coupling, duration = one physics step."""
        self.table.set_motion(end_position, end_quaternion, duration, start_position, start_quaternion,
                              shapes, scenes)
        self._dirty = True

    def set_param(self, p: str, values: Any) -> None:
        super().set_param(p, values)
        self._dirty = True  # friction_scale enters the packed motion table (begin_step)

    def set_friction(self, mu: Any, shapes: Any = None, scenes: Any = None) -> None:
        """Coulomb coefficient per scene and shape (inf: sticky, 0: slip)."""
        self.table.set_mu(mu, shapes, scenes)
        self._dirty = True

    def set_shape_active(self, mask: Any, shapes: Any = None, scenes: Any = None) -> None:
        """Per-scene, per-shape on/off at run time (the whole set: `solver.set_active(name, mask)`)."""
        self.table.set_active(mask, shapes, scenes)
        self._dirty = True

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current poses ([B, S, 3] m, [B, S, 4] wxyz) at the end of the last step."""
        return self.table.current()

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Current twists ([B, S, 3] m/s, [B, S, 3] rad/s)."""
        return self.table.velocity()

    def friction(self) -> np.ndarray:
        return self.table.mu.copy()

    # ---- host API: reaction ----------------------------------------------------------------------
    def reset_reaction(self) -> None:
        """Zero the reaction accumulators and start a new window."""
        field_tree.fill(self.impulse, 0.0)
        field_tree.fill(self.angular_impulse, 0.0)
        self._window = 0.0

    @property
    def reaction_window(self) -> float:
        """Simulated time [s] accumulated since the last reset."""
        return self._window

    def reaction_impulse(self) -> tuple[np.ndarray, np.ndarray]:
        """Impulse [N s] and angular impulse about each shape's origin [N m s] the material gave
        each shape over the window: ([B, S, 3], [B, S, 3]), world frame."""
        return self.impulse.to_numpy().astype(np.float64), self.angular_impulse.to_numpy().astype(np.float64)

    def reaction(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean force [N] and torque about each shape's origin [N m] over the window ([B, S, 3] each)."""
        if self._window <= 0.0:
            raise ConfigError(f"{self.name}: the reaction window is empty (no step since the last reset)")
        J, L = self.reaction_impulse()
        return J / self._window, L / self._window

    def pop_reaction(self) -> tuple[np.ndarray, np.ndarray]:
        """reaction() then reset_reaction(): one call per physics step in a coupling loop."""
        out = self.reaction()
        self.reset_reaction()
        return out

    # ---- solver hooks ----------------------------------------------------------------------------
    def max_speed(self) -> float:
        """Fastest shape point now [m/s] (|v| + |w| r; r capped at 10 m for planes)."""
        if not self.built:
            return 0.0
        return float(self.table.max_speed(np.minimum(self._radius, 10.0)).max())

    def begin_step(self, n_substeps: int, dt: float) -> None:
        step_len = n_substeps * dt
        vmax = self.table.max_speed(np.minimum(self._radius, 10.0))
        ratio = vmax * dt / self._dx
        if np.any(ratio > self.max_cfl):
            b = int(np.argmax(ratio))
            raise StabilityError(
                f"{self.name}: a collider point moves {vmax[b]:.4g} m/s in scene {b}, i.e. "
                f"{ratio[b]:.3g} dx per substep > max_cfl = {self.max_cfl} (dt = {dt:.4g} s, dx = {self._dx:.4g} m): "
                f"it could pass through material; use more substeps per step (dt <= {self.max_cfl * self._dx / vmax[b]:.3g} s)")
        if self._dirty or step_len != self._step_len or np.any(self.table.mode == M.WINDOW) or \
                np.any(self.table.v != 0) or np.any(self.table.w != 0):
            packed = self.table.pack(step_len)
            mu, scale = packed[..., M.MU], self._host_values["friction_scale"][:, None]
            sticky = mu > STICKY_MU
            packed[..., M.MU] = np.where(sticky, mu, np.where(sticky, 0.0, mu) * scale)  # no inf * 0
            self.motion.from_numpy(packed)
            sweep = self.table.swept_spheres(packed, self._radius + self._skin)
            self.sweep.from_numpy(sweep)
            self.group_sweep.from_numpy(M.enclosing_spheres(sweep, self._group_starts))
            self._dirty = False
        self._step_len = step_len

    def end_step(self) -> None:
        self.table.advance(self._step_len)
        self._window += self._step_len

    # ---- kernel side -----------------------------------------------------------------------------
    @ti.func
    def _vec(self, b, s, k: ti.template(), n: ti.template()):
        out = ti.Vector([0.0] * n)
        for c in ti.static(range(n)):
            out[c] = self.motion[b, s, k + c]
        return out

    @ti.func
    def _position(self, b, s, alpha):
        p0 = self._vec(b, s, M.P0, 3)
        p = p0
        if self.motion[b, s, M.MODE] == M.WINDOW:
            lam = ti.min(self.motion[b, s, M.LAM0] + alpha * self.motion[b, s, M.RATE], 1.0)
            p = (1.0 - lam) * p0 + lam * self._vec(b, s, M.P1, 3)
        else:
            p = p0 + (alpha * self.motion[b, s, M.TSTEP]) * self._vec(b, s, M.V, 3)
        return p

    @ti.func
    def _frame(self, b, s, alpha):
        """Orientation matrix and twist (v, w) of shape s in scene b at fraction alpha of the step."""
        q0 = self._vec(b, s, M.Q0, 4)
        v = self._vec(b, s, M.V, 3)
        w = self._vec(b, s, M.W, 3)
        q = q0
        if self.motion[b, s, M.MODE] == M.WINDOW:
            raw = self.motion[b, s, M.LAM0] + alpha * self.motion[b, s, M.RATE]
            q = slerp(q0, self._vec(b, s, M.Q1, 4), ti.min(raw, 1.0))
            if raw > 1.0 + 1e-6:  # the window is over: the end pose holds still
                v = ti.math.vec3(0.0, 0.0, 0.0)
                w = ti.math.vec3(0.0, 0.0, 0.0)
        else:
            q = quat_mul(quat_from_rotvec((alpha * self.motion[b, s, M.TSTEP]) * w), q0)
        return quat_to_mat(q), v, w

    @ti.func
    def shape_sdf(self, s, xl):
        """(phi, outward normal) of shape s at local point xl; only the kinds present are compiled."""
        phi = 1e30
        n = ti.math.vec3(0.0, 0.0, 1.0)
        kind = self.kind[s]
        for k in ti.static(self._analytic_present):
            if kind == k:
                phi, n = prim.sdf_analytic(k, xl, self.prm_shape[s])
        if ti.static(self._has_mesh):
            if kind == prim.MESH:
                phi, n = self.volumes.sample(self.vol_id[s], xl)
        return phi, n

    @ti.func
    def _inside(self, c, x):
        return (x - ti.Vector([c[0], c[1], c[2]])).norm_sqr() < c[3]

    @ti.func
    def _near(self, b, s, x):
        """Broad phase: x inside shape s's swept sphere this step (False for an inactive shape).
        One 16-byte read per shape; most (node, shape) pairs stop here, and the group spheres
        (a hand's links) skip whole runs of shapes (a hand has ~70 pieces on ~15 links)."""
        return self._inside(self.sweep[b, s], x)

    @ti.func
    def _probe(self, b, s, x, alpha):
        """Shape s at x (inside its swept sphere): origin p, d = x - p, orientation R, twist (vl, w)
        and the SDF (phi, local normal); phi = 1e30 beyond the exact bound (no frame or SDF cost)."""
        p = self._position(b, s, alpha)
        d = x - p
        R = ti.Matrix.identity(ti.f32, 3)
        vl = ti.math.vec3(0.0, 0.0, 0.0)
        w = ti.math.vec3(0.0, 0.0, 0.0)
        phi = 1e30
        nl = ti.math.vec3(0.0, 0.0, 1.0)
        if d.norm() < self.bound[s]:
            R, vl, w = self._frame(b, s, alpha)
            phi, nl = self.shape_sdf(s, R.transpose() @ d)
        return p, d, R, vl, w, phi, nl

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        for g in range(self.n_groups):
            if self._inside(self.group_sweep[b, g], x):
                for s in range(self.group_start[g], self.group_start[g + 1]):
                    if self._near(b, s, x):
                        p, d, R, vl, w, phi, nl = self._probe(b, s, x, alpha)
                        if phi < self._skin:
                            v_new = project_velocity(v, vl + w.cross(d), R @ nl, self.motion[b, s, M.MU])
                            dp = m * (v - v_new)  # momentum the node gave the shape this substep
                            self.impulse[b, s] += dp
                            self.angular_impulse[b, s] += d.cross(dp)
                            v = v_new
        return v

    @ti.func
    def guard_particle(self, b, x, v, m, alpha):
        """Put a particle that ended inside a shape back on its surface (no tunnelling); its
        momentum change joins the shape's reaction like the grid's."""
        for g in range(self.n_groups):
            if self._inside(self.group_sweep[b, g], x):
                for s in range(self.group_start[g], self.group_start[g + 1]):
                    if self._near(b, s, x):
                        p, d, R, vl, w, phi, nl = self._probe(b, s, x, alpha)
                        if phi < 0.0:
                            n = R @ nl
                            x = x - phi * n
                            v_new = project_velocity(v, vl + w.cross(x - p), n, self.motion[b, s, M.MU])
                            dp = m * (v - v_new)
                            self.impulse[b, s] += dp
                            self.angular_impulse[b, s] += (x - p).cross(dp)
                            v = v_new
        return x, v

    @ti.func
    def apply_particle(self, b, p, x, v, m, dt, t, alpha):
        if ti.static(self.guard):
            x, v = self.guard_particle(b, x, v, m, alpha)
        return x, v
