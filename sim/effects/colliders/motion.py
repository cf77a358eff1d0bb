"""Host-side motion of the collider shapes: per scene and shape, a pose that moves during a step.

Two modes per (scene, shape):
  twist   set_pose / set_velocity: the pose at the start of the step and a constant twist
          (linear velocity v of the origin, angular velocity w, world frame); within the step
          p(tau) = p0 + v tau, q(tau) = exp(w tau) q0, tau = alpha T (T the step's length).
  window  set_motion(start, end, duration): lerp of the position and slerp (shortest arc) of the
          orientation, lam = elapsed / duration; the velocities consistent with it are constant,
          v = (p1 - p0) / duration, w = axis * angle / duration; after the window the end pose holds
          (velocity 0). At lam = 1 the end pose is reproduced exactly (see crosshand.sim.sdf.rigid).
A point fixed to the shape moves with v + w x (x - p), the rigid velocity the projection uses.

The table is float64 numpy; `pack` turns it into the [B, S, K] float32 array the kernels read, once
per `solver.step` call (not per substep).
"""
from __future__ import annotations

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.core.frames import quat_multiply, quat_slerp

TWIST, WINDOW = 0, 1
# packed layout (floats per scene and shape)
P0, Q0, P1, Q1, V, W = 0, 3, 7, 10, 14, 17
MODE, LAM0, RATE, TSTEP, MU, ACTIVE = 20, 21, 22, 23, 24, 25
K = 26


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """[..., 4] -> [..., 3], the shortest rotation (w >= 0 branch)."""
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return q[..., 1:] * scale


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    k = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-300), 0.5)
    return np.concatenate([np.cos(half), r * k], -1)


def _normalized(q: np.ndarray, where: str) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-6):
        raise ConfigError(f"{where}: quaternion has zero norm")
    return q / n


class MotionTable:
    """Poses, twists, friction and active flags of S shapes in B scenes."""

    def __init__(self, batch: int, positions: np.ndarray, quaternions: np.ndarray, mu: np.ndarray,
                 active: np.ndarray, names: list[str], owner: str):
        S = len(names)
        self.B, self.S, self.names, self.owner = batch, S, list(names), owner
        self.p0 = np.broadcast_to(np.asarray(positions, float), (batch, S, 3)).copy()
        self.q0 = np.broadcast_to(np.asarray(quaternions, float), (batch, S, 4)).copy()
        self.p1 = self.p0.copy()
        self.q1 = self.q0.copy()
        self.v = np.zeros((batch, S, 3))
        self.w = np.zeros((batch, S, 3))
        self.mode = np.full((batch, S), TWIST, np.int32)
        self.duration = np.ones((batch, S))
        self.elapsed = np.zeros((batch, S))
        self.mu = np.broadcast_to(np.asarray(mu, float), (batch, S)).copy()
        self.active = np.broadcast_to(np.asarray(active, bool), (batch, S)).copy()

    # ---- selection ---------------------------------------------------------------------------
    def shape_index(self, shapes) -> np.ndarray:
        if shapes is None:
            return np.arange(self.S)
        items = [shapes] if isinstance(shapes, (str, int, np.integer)) else list(shapes)
        out = []
        for s in items:
            if isinstance(s, str):
                if s not in self.names:
                    raise ConfigError(f"{self.owner}: unknown shape {s!r}; shapes: {', '.join(self.names)}")
                out.append(self.names.index(s))
            else:
                if not 0 <= int(s) < self.S:
                    raise ConfigError(f"{self.owner}: shape index {s} out of range [0, {self.S})")
                out.append(int(s))
        return np.asarray(out, int)

    def scene_index(self, scenes) -> np.ndarray:
        if scenes is None:
            return np.arange(self.B)
        idx = np.atleast_1d(np.asarray(scenes, int))
        if np.any((idx < 0) | (idx >= self.B)):
            raise ConfigError(f"{self.owner}: scene index out of range [0, {self.B}): {idx.tolist()}")
        return idx

    def _values(self, name: str, value, sel, k: int | None) -> np.ndarray:
        bi, si = sel
        shape = (len(bi), len(si)) + ((k,) if k else ())
        arr = np.asarray(value, dtype=float)
        if len(si) == 1 and arr.ndim == len(shape) - 1 and arr.ndim >= 1 and arr.shape[0] == len(bi) \
                and (k is None or arr.shape[-1] == k):
            arr = np.expand_dims(arr, 1)  # one shape, per-scene values [scenes, (k)]
        try:
            arr = np.broadcast_to(arr, shape)
        except ValueError:
            raise ConfigError(f"{self.owner}.{name}: expected shape {shape} (scenes x shapes"
                              f"{' x ' + str(k) if k else ''}) or broadcastable, got {arr.shape}") from None
        if not np.all(np.isfinite(arr)) and name != "mu":
            bad = np.argwhere(~np.isfinite(arr.reshape(len(bi), len(si), -1)))[0]
            raise ConfigError(f"{self.owner}.{name}: NaN or inf for scene {int(bi[bad[0]])}, shape "
                              f"{self.names[si[bad[1]]]!r}")
        return arr

    # ---- setters -----------------------------------------------------------------------------
    def current(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose now (the end of the last step): ([B, S, 3], [B, S, 4])."""
        lam = np.clip(self.elapsed / self.duration, 0.0, 1.0)
        win = self.mode == WINDOW
        p = np.where(win[..., None], (1 - lam[..., None]) * self.p0 + lam[..., None] * self.p1, self.p0)
        q = np.where(win[..., None], quat_slerp(self.q0, self.q1, lam[..., None]), self.q0)
        q = np.where((win & (lam >= 1.0))[..., None], self.q1, q)
        return p, q

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Twist now: ([B, S, 3], [B, S, 3]); zero once a window has ended."""
        done = (self.mode == WINDOW) & (self.elapsed >= self.duration * (1 - 1e-9))
        return np.where(done[..., None], 0.0, self.v), np.where(done[..., None], 0.0, self.w)

    def _freeze_current(self, bi, si) -> None:
        """Turn the selected (scene, shape)s into twist mode at their current pose and twist."""
        p, q = self.current()
        v, w = self.velocity()
        ix = np.ix_(bi, si)
        self.p0[ix], self.q0[ix], self.v[ix], self.w[ix] = p[ix], q[ix], v[ix], w[ix]
        self.mode[ix] = TWIST
        self.elapsed[ix] = 0.0

    def set_pose(self, position, quaternion, shapes=None, scenes=None) -> None:
        sel = (self.scene_index(scenes), self.shape_index(shapes))
        p = self._values("set_pose position", position, sel, 3)
        q = _normalized(self._values("set_pose quaternion", quaternion, sel, 4), f"{self.owner}.set_pose")
        self._freeze_current(*sel)
        ix = np.ix_(*sel)
        self.p0[ix], self.q0[ix] = p, q

    def set_velocity(self, linear, angular=(0.0, 0.0, 0.0), shapes=None, scenes=None) -> None:
        sel = (self.scene_index(scenes), self.shape_index(shapes))
        v = self._values("set_velocity linear", linear, sel, 3)
        w = self._values("set_velocity angular", angular, sel, 3)
        self._freeze_current(*sel)
        ix = np.ix_(*sel)
        self.v[ix], self.w[ix] = v, w

    def set_motion(self, end_position, end_quaternion, duration: float, start_position=None,
                   start_quaternion=None, shapes=None, scenes=None) -> None:
        sel = (self.scene_index(scenes), self.shape_index(shapes))
        if not (np.isfinite(duration) and duration > 0):
            raise ConfigError(f"{self.owner}.set_motion: duration must be > 0 s, got {duration}")
        p1 = self._values("set_motion end position", end_position, sel, 3)
        q1 = _normalized(self._values("set_motion end quaternion", end_quaternion, sel, 4),
                         f"{self.owner}.set_motion")
        cur_p, cur_q = self.current()
        ix = np.ix_(*sel)
        p0 = cur_p[ix] if start_position is None else self._values("set_motion start position", start_position, sel, 3)
        q0 = cur_q[ix] if start_quaternion is None else _normalized(
            self._values("set_motion start quaternion", start_quaternion, sel, 4), f"{self.owner}.set_motion")
        self.p0[ix], self.q0[ix], self.p1[ix], self.q1[ix] = p0, q0, p1, q1
        self.v[ix] = (p1 - p0) / duration
        self.w[ix] = quat_to_rotvec(quat_multiply(q1, quat_conj(q0))) / duration
        self.mode[ix] = WINDOW
        self.duration[ix] = duration
        self.elapsed[ix] = 0.0

    def set_mu(self, mu, shapes=None, scenes=None) -> None:
        sel = (self.scene_index(scenes), self.shape_index(shapes))
        m = self._values("mu", mu, sel, None)
        if np.any(np.isnan(m)) or np.any(m < 0):
            raise ConfigError(f"{self.owner}: mu must be >= 0 (inf: sticky), got {m.ravel()[0]}")
        self.mu[np.ix_(*sel)] = m

    def set_active(self, mask, shapes=None, scenes=None) -> None:
        sel = (self.scene_index(scenes), self.shape_index(shapes))
        self.active[np.ix_(*sel)] = np.broadcast_to(np.asarray(mask, bool), (len(sel[0]), len(sel[1])))

    # ---- per step ----------------------------------------------------------------------------
    def pack(self, step_len: float) -> np.ndarray:
        """[B, S, K] float32 for the kernels of a step of length step_len [s]."""
        out = np.zeros((self.B, self.S, K), np.float32)
        out[..., P0:P0 + 3], out[..., Q0:Q0 + 4] = self.p0, self.q0
        out[..., P1:P1 + 3], out[..., Q1:Q1 + 4] = self.p1, self.q1
        out[..., V:V + 3], out[..., W:W + 3] = self.v, self.w
        out[..., MODE] = self.mode
        lam0 = self.elapsed / self.duration
        rate = step_len / self.duration
        # a window that is exactly this step: lam = alpha, bit-exact 1 at the last substep
        exact = (self.elapsed == 0.0) & (np.abs(rate - 1.0) < 1e-6)
        # a longer window whose end falls on this step's end: make lam0 + 1 * rate round to >= 1 in
        # float32 so the clamp min(lam, 1) lands on the end pose exactly at the last substep
        ends_here = (self.mode == WINDOW) & (np.abs(self.elapsed + step_len - self.duration) <= 1e-9 * self.duration)
        rate = np.where(ends_here & ~exact, (1.0 - lam0) * (1.0 + 1e-6), rate)
        out[..., LAM0] = np.where(exact, 0.0, lam0)
        out[..., RATE] = np.where(exact, 1.0, rate)
        out[..., TSTEP] = step_len
        out[..., MU] = self.mu
        out[..., ACTIVE] = self.active
        return out

    def swept_spheres(self, packed: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """[B, S, 4] float32 (centre xyz, radius^2; -1 for an inactive shape): a sphere holding
        every point within `bound` [S] of the shape's origin during the step `packed` describes.
        Both modes move the origin along a straight segment over alpha in [0, 1] (lerp, or
        p0 + alpha T v) and rotate about it, so the segment's midpoint with radius half its length
        plus the bound covers the whole step: the kernels' exact tests only run inside it."""
        p = packed.astype(np.float64)
        start = p[..., P0:P0 + 3]
        lam0 = np.minimum(p[..., LAM0], 1.0)[..., None]
        lam1 = np.minimum(p[..., LAM0] + p[..., RATE], 1.0)[..., None]
        seg = p[..., P1:P1 + 3] - start
        window = (p[..., MODE] == WINDOW)[..., None]
        a = np.where(window, start + lam0 * seg, start)
        b = np.where(window, start + lam1 * seg, start + p[..., TSTEP:TSTEP + 1] * p[..., V:V + 3])
        r = 0.5 * np.linalg.norm(b - a, axis=-1) + bound[None, :]
        r = r * (1.0 + 1e-5) + 1e-6  # float32 round-off of the kernels' own pose arithmetic
        out = np.empty(p.shape[:2] + (4,), np.float32)
        out[..., :3] = 0.5 * (a + b)
        out[..., 3] = np.where(p[..., ACTIVE] != 0.0, np.minimum(r, 1e15) ** 2, -1.0)
        return out

    def advance(self, step_len: float) -> None:
        """The end of a step: twists integrate their pose (exactly, constant twist), windows age."""
        tw = self.mode == TWIST
        if np.any(tw):
            self.p0 = np.where(tw[..., None], self.p0 + self.v * step_len, self.p0)
            q = quat_multiply(rotvec_to_quat(self.w * step_len), self.q0)
            self.q0 = np.where(tw[..., None], q / np.linalg.norm(q, axis=-1, keepdims=True), self.q0)
        elapsed = self.elapsed + step_len
        # a window ending with this step ends exactly (summed step lengths round)
        elapsed = np.where(np.abs(elapsed - self.duration) <= 1e-9 * self.duration, self.duration, elapsed)
        self.elapsed = np.where(tw, 0.0, elapsed)

    def max_speed(self, radius: np.ndarray) -> np.ndarray:
        """[B] fastest point speed of the active shapes, |v| + |w| r (r: bounding radius, capped)."""
        v, w = self.velocity()
        s = np.linalg.norm(v, axis=-1) + np.linalg.norm(w, axis=-1) * radius[None, :]
        return np.where(self.active, s, 0.0).max(axis=1)


def enclosing_spheres(spheres: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """[B, S, 4] swept spheres (radius^2, -1 inactive) -> [B, G, 4] one sphere per group of
    consecutive shapes starting at `starts` [G], holding every active member (-1: none active).
    Centre: the members' mean centre (not the smallest sphere, but cheap and always enclosing)."""
    c = spheres[..., :3].astype(np.float64)
    live = spheres[..., 3] >= 0.0
    r = np.sqrt(np.where(live, spheres[..., 3], 0.0).astype(np.float64))
    w = live.astype(np.float64)
    count = np.add.reduceat(w, starts, axis=1)
    centre = np.add.reduceat(c * w[..., None], starts, axis=1) / np.maximum(count, 1.0)[..., None]
    owner = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, spheres.shape[1])))
    reach = np.where(live, np.linalg.norm(c - centre[:, owner], axis=-1) + r, -np.inf)
    radius = np.maximum.reduceat(reach, starts, axis=1)
    out = np.empty(count.shape + (4,), np.float32)
    out[..., :3] = centre
    out[..., 3] = np.where(count > 0, (np.minimum(radius, 1e15) * (1.0 + 1e-5) + 1e-6) ** 2, -1.0)
    return out
