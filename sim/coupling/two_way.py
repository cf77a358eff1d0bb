"""Two-way coupling of B SAPIEN hand articulations with one batched MPM solver.

One physics step of length h = n dt (n MPM substeps of dt), for all B scenes:

    1. apply the pending MPM reaction (force, torque about each link's COM; from the previous step)
       to the SAPIEN links                                              -- force lagged by one step
    2. read link poses X0 (start), step every SAPIEN scene once by h, read link poses X1 (end)
    3. every collider shape (a convex piece of a link) moves from X0 to X1 over the n substeps
       (lerp + slerp at alpha = (k + 1) / n inside the kernels, velocity (X1 - X0) / h): the
       colliders follow exactly the path SAPIEN integrated                 -- kinematics exact
    4. solver.step(n): the grid velocity is projected against every shape with Coulomb friction,
       the particle guard puts back particles that ended inside one; the removed momentum is
       accumulated per shape (impulse J_s, angular impulse L_s about the shape's origin)
    5. per link l: F_l = sum_s J_s / h, tau_l = sum_s (L_s + (p_s - c_l) x J_s) / h with the
       shape origin p_s and link COM c_l at mid-step; clamp; relax; pending for the next step.
    Contact flags (crosshand.sim.coupling.contact): a particle within the contact distance of a link's
    surface, or a reaction above contact_force; measured on demand by `measure_contact`.

Why this staggering (and not extrapolated poses with current forces): the material never sees a
link where SAPIEN did not put it, so contact geometry, no-tunnelling and the wrist's motion through
the dough are as exact as the collider projection itself; the price is an explicit (one step late)
force on the articulation. Stability of the lag (see README.md): with the links' implicit PD drives
(stiffness k, damping c, effective mass m at the contact) the lagged reaction with dough stiffness
K and damping C (from the grid projection, C ~ rho A dx / dt per contact area A) stays stable while
h C < 2 m + h c and h^2 K < 2 (m + h c + h^2 k); beyond that shorten physics_dt (more coupling
steps, same MPM substeps) or use relaxation < 1. The force clamps are a safety net, not a model.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from crosshand.core.frames import quat_multiply, quat_to_matrix
from crosshand.sim.coupling.config import CouplingConfig
from crosshand.sim.coupling.link_colliders import LinkColliders
from crosshand.sim.coupling.state import CouplingState

if TYPE_CHECKING:
    from crosshand.robots.sapien_hand import SapienHand
    from crosshand.sim.mpm.solver import Solver


def link_poses_pq(sh: "SapienHand") -> tuple[np.ndarray, np.ndarray]:
    """World link frames of hand.link_names as (positions [L, 3], quaternions wxyz [L, 4])."""
    pq = np.array([np.concatenate([pose.p, pose.q]) for pose in (c.entity_pose for c in sh.link_order)], np.float64)
    return pq[:, :3], pq[:, 3:]


def stacked_link_poses(hands: Sequence["SapienHand"]) -> tuple[np.ndarray, np.ndarray]:
    """link_poses_pq of every scene's hand: ([B, L, 3], [B, L, 4])."""
    poses = [link_poses_pq(sh) for sh in hands]
    return np.stack([p for p, _ in poses]), np.stack([q for _, q in poses])


def link_com_local(sh: "SapienHand") -> np.ndarray:
    """[L, 3] centre of mass of each link in its link frame (what PhysX uses)."""
    return np.array([c.cmass_local_pose.p for c in sh.link_order], np.float64)


def _clamp_norm(v: np.ndarray, limit: float) -> tuple[np.ndarray, int]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    over = n > limit
    return np.where(over, v * (limit / np.maximum(n, 1e-300)), v), int(over.sum())


class HandMPMCoupling:
    """The recipe above for one hand per scene; `effect` is the solver's collider set of the hand."""

    def __init__(self, solver: "Solver", effect: str, colliders: LinkColliders, com_local: np.ndarray,
                 config: CouplingConfig, substeps: int, physics_dt: float):
        self.solver = solver
        self.effect_name = effect
        self.effect = solver.effects[effect]
        if self.effect.n_shapes != colliders.n_shapes:
            raise ValueError(f"collider effect {effect!r} has {self.effect.n_shapes} shapes, the hand {colliders.n_shapes}")
        self.colliders = colliders
        self.config = config
        self.substeps = int(substeps)
        self.h = float(physics_dt)
        self.B = solver.batch
        self.L = colliders.n_links
        self.com_local = np.asarray(com_local, np.float64)  # [L, 3]
        # [S, 4, 4] -> translation [S, 3] and rotation quaternion [S, 4] of each shape in its link
        from crosshand.core.frames import matrix_to_quat

        self._t_sl = colliders.shape_in_link[:, :3, 3].copy()
        self._q_sl = matrix_to_quat(colliders.shape_in_link[:, :3, :3])
        self._member = np.zeros((colliders.n_shapes, self.L))  # shape s belongs to link shape_link[s]
        self._member[np.arange(colliders.n_shapes), colliders.shape_link] = 1.0
        self.state = CouplingState.zeros(self.B, self.L)
        self._contact = None  # LinkContact, built on the first measurement
        self.clamped = 0  # links whose force or torque hit a clamp since construction (diagnostics)
        self.effect.set_friction(config.friction)

    # ---- poses -------------------------------------------------------------------------------
    def shape_poses(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link poses ([B, L, 3], [B, L, 4]) -> shape poses ([B, S, 3], [B, S, 4])."""
        li = self.colliders.shape_link
        R = quat_to_matrix(q[:, li])  # [B, S, 3, 3]
        ps = p[:, li] + np.einsum("bsij,sj->bsi", R, self._t_sl)
        qs = quat_multiply(q[:, li], np.broadcast_to(self._q_sl, q[:, li].shape))
        return ps, qs

    def com_world(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """[B, L, 3] link centres of mass in the world."""
        return p + np.einsum("blij,lj->bli", quat_to_matrix(q), self.com_local)

    def place(self, p: np.ndarray, q: np.ndarray) -> None:
        """Put the colliders at the links' poses now (reset, set_state), at rest."""
        ps, qs = self.shape_poses(p, q)
        self.effect.set_pose(ps, qs)
        self.effect.set_velocity(np.zeros_like(ps))
        self.effect.reset_reaction()

    # ---- one physics step --------------------------------------------------------------------
    def mpm_step(self, start: tuple[np.ndarray, np.ndarray], end: tuple[np.ndarray, np.ndarray]) -> CouplingState:
        """Steps 3-5: move the colliders from the start to the end link poses over n substeps, step
        the solver, return the per-link reaction (also stored as the pending state)."""
        (p0, q0), (p1, q1) = start, end
        ps0, qs0 = self.shape_poses(p0, q0)
        ps1, qs1 = self.shape_poses(p1, q1)
        eff = self.effect
        eff.reset_reaction()
        eff.set_motion(ps1, qs1, self.h, start_position=ps0, start_quaternion=qs0)
        self.solver.step(self.substeps)
        J, Lang = eff.reaction_impulse()  # [B, S, 3] N s, N m s about each shape's origin
        li = self.colliders.shape_link
        ps_mid = 0.5 * (ps0 + ps1)
        c_mid = 0.5 * (self.com_world(p0, q0) + self.com_world(p1, q1))  # [B, L, 3]
        ang = Lang + np.cross(ps_mid - c_mid[:, li], J)  # about the link COM
        # per-link sums over the link's shapes as one matmul with the [S, L] membership matrix
        force = np.einsum("bsk,sl->blk", J, self._member) / self.h
        torque = np.einsum("bsk,sl->blk", ang, self._member) / self.h
        cfg = self.config
        force, nf = _clamp_norm(force, cfg.max_force)
        torque, nt = _clamp_norm(torque, cfg.max_torque)
        self.clamped += nf + nt
        r = cfg.relaxation
        if r < 1.0:
            force = r * force + (1.0 - r) * self.state.force
            torque = r * torque + (1.0 - r) * self.state.torque
        # contact is geometric and measured on demand (measure_contact): carried over unchanged here
        self.state = CouplingState(force, torque, self.state.contact, self.state.gap)
        return self.state

    def measure_contact(self, x: np.ndarray, active: np.ndarray) -> CouplingState:
        """Contact flags and gaps (crosshand.sim.coupling.contact) of particles x [B, N, 3] (active
        [B, N]) against the colliders where the last step left them, or the last step's reaction on a
        link above contact_force; stored in the state."""
        if self._contact is None:
            from crosshand.sim.coupling.contact import LinkContact

            self._contact = LinkContact.of_effect(self.effect, self.colliders.shape_link, self.L)
        d_c = self.contact_distance
        gap = self._contact.gaps(*self.effect.pose(), x, active, reach=d_c)
        pushed = np.linalg.norm(self.state.force, axis=-1) > self.config.contact_force
        self.state = CouplingState(self.state.force, self.state.torque, (gap < d_c) | pushed, gap)
        return self.state

    @property
    def contact_distance(self) -> float:
        """d_c [m]: coupling.contact_distance, else the colliders' contact layer (coupling.skin, dx / 2)."""
        c = self.config.contact_distance
        if c is None:
            c = self.config.skin
        return float(c) if c is not None else 0.5 * float(self.solver.dx)

    def physics_step(self, hands: Sequence["SapienHand"], scenes: Sequence) -> CouplingState:
        """Steps 1-5 for all scenes (SAPIEN and MPM advance by one physics step h). A non-finite
        reaction or link pose (a dead link) raises SimulationError naming the scene and link, with
        `scenes` set to the affected scenes, before it reaches SAPIEN or the material."""
        if self.config.two_way:
            self._refuse_nonfinite(np.concatenate([self.state.force, self.state.torque], axis=-1),
                                   "the MPM reaction on it is not finite (the material blew up; see "
                                   "the solver's stability settings)")
            for b, sh in enumerate(hands):
                sh.apply_link_force_torque(self.state.force[b], self.state.torque[b])
        start = stacked_link_poses(hands)
        for scene in scenes:
            scene.step()
        end = stacked_link_poses(hands)
        self._refuse_nonfinite(np.concatenate(end, axis=-1),
                               "its pose is not finite after the SAPIEN step (the articulation blew up: "
                               "forces too large for physics_dt, see sim/coupling/README.md, stability)")
        return self.mpm_step(start, end)

    def _refuse_nonfinite(self, per_link: np.ndarray, why: str) -> None:
        """per_link [B, L, k]: raise SimulationError for the scenes holding a NaN / inf."""
        bad = ~np.isfinite(per_link).all(axis=-1)  # [B, L]
        if bad.any():
            from crosshand.core.errors import SimulationError

            scenes = [int(b) for b in np.flatnonzero(bad.any(axis=1))]
            link = self.colliders.link_names[int(np.flatnonzero(bad[scenes[0]])[0])]
            err = SimulationError(f"scene {scenes[0]}: hand link {link!r} is dead: {why} "
                                  f"(scenes affected: {scenes})")
            err.scenes = scenes  # type: ignore[attr-defined]  (the generator reruns the others)
            raise err

    # ---- state -------------------------------------------------------------------------------
    def get_state(self) -> CouplingState:
        return self.state.copy()

    def set_state(self, state: CouplingState) -> None:
        if state.force.shape != (self.B, self.L, 3):
            from crosshand.core.errors import SchemaError

            raise SchemaError(f"coupling state force has shape {state.force.shape}, expected {(self.B, self.L, 3)}")
        self.state = state.copy()
