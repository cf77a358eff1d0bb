"""Replay measured hand motion through the simulator, many parameter sets side by side.

One batched solve holds `model.scenes` scenes: each is one (parameter set, episode, start frame)
job, with its own initial state (filled into the measured cloud of its start frame), its own hand
proxy motion (the measured link poses, linearly interpolated within each frame by the colliders'
motion windows) and its own per-scene parameters (`Solver.set_param`). Scenes, particle capacity and
the static model (every candidate effect present, at its off value unless set) are fixed, so every
run of a diagnosis reuses one compiled engine.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.diagnose import hand_proxy
from crosshand.diagnose.fill import fill_cloud
from crosshand.diagnose.measured import Measurement
from crosshand.diagnose.model import DiagnosisModel

MEASUREMENT_PREFIX = "observe."   # measurement parameters: not solver parameters
# measurement parameters that move the measured points themselves (so also the shape filled into
# the first frame's cloud): they change the simulation's initial state, unlike a time offset
POINT_CORRECTIONS = ("observe.extrinsic_offset", "observe.depth_bias")


def view_rays(m: Measurement, t: int, k: int = 12, facing: float = 0.15) -> np.ndarray:
    """[M, 3] expected unit ray (camera -> point) of each measured point of frame t.

    A fused cloud does not say which camera saw a point; the cameras that can see it are those its
    surface faces (normal from the PCA of its k nearest points, oriented away from the cloud's
    centroid; cos(normal, towards camera) > `facing`), and voxel thinning keeps one of them at
    random, so the expected ray is their mean (all cameras where none faces it)."""
    from scipy.spatial import cKDTree

    if not len(m.camera_eyes):
        raise ConfigError(f"{m.name}: no camera extrinsics in the file: a depth bias cannot be modelled")
    cache = m.__dict__.setdefault("_view_rays", {})   # the same rays for every parameter set
    if (t, k, facing) in cache:
        return cache[(t, k, facing)]
    pts = m.points(t)
    kk = min(k, len(pts))
    _, idx = cKDTree(pts).query(pts, k=kk)
    nb = pts[idx]
    c = nb.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(nb - c)
    n = vt[:, 2, :]
    n *= np.where(np.einsum("mi,mi->m", n, pts - pts.mean(axis=0)) < 0, -1.0, 1.0)[:, None]
    rays = pts[:, None, :] - m.camera_eyes[None]                     # [M, C, 3] camera -> point
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    sees = np.einsum("mci,mi->mc", -rays, n) > facing
    sees[~sees.any(axis=1)] = True
    out = np.einsum("mc,mci->mi", sees.astype(float), rays) / sees.sum(axis=1, keepdims=True)
    cache[(t, k, facing)] = out
    return out


def corrected_points(m: Measurement, t: int, params: dict[str, Any] | None) -> np.ndarray:
    """Measured points of frame t with the measurement effects taken out: a rigid displacement of
    the rig's cloud relative to the world of the hand and the table (`observe.extrinsic_offset`,
    [m], the camera registration error as it shows in the fused cloud) and a depth bias
    (`observe.depth_bias` [m]: every depth reads b too far, moving a point b along its ray):
    x_true = x_measured - offset - b u (u: view_rays)."""
    pts = m.points(t)
    if not params:
        return pts
    off = np.asarray(params.get("observe.extrinsic_offset", (0.0, 0.0, 0.0)), float)
    b = float(params.get("observe.depth_bias", 0.0))
    if not off.any() and b == 0.0:
        return pts
    out = pts - off
    if b != 0.0:
        out = out - b * view_rays(m, t)
    return out


def correction_key(params: dict[str, Any] | None) -> tuple:
    """The point corrections of a parameter set (empty: none), hashable."""
    if not params:
        return ()
    return tuple((k, tuple(np.round(np.atleast_1d(np.asarray(params[k], float)), 12).tolist()))
                 for k in POINT_CORRECTIONS if k in params and np.any(np.asarray(params[k], float) != 0.0))


@dataclass
class Job:
    """One scene of a batched replay."""
    episode: int                  # index into the replay's measurements
    start: int                    # first frame (initial state filled from its cloud)
    n_frames: int                 # frames predicted, start included
    params: dict[str, Any]        # '<instance>.<param>' -> value (observe.* applied afterwards)


class Replay:
    """Batched replays of measured episodes for one model (one compiled engine)."""

    def __init__(self, model: DiagnosisModel, measurements: Sequence[Measurement], extra_effects: dict | None = None):
        """extra_effects: effects added to the solver beyond the library (a benchmark's hidden
        out-of-library effect: the world that made the data, not a model the diagnosis knows)."""
        from crosshand.diagnose.library import augmented_solver_config

        model.validate()
        self.model = model
        self.measurements = list(measurements)
        if not self.measurements:
            raise ConfigError("replay: no measured episode")
        dts = {round(m.dt, 9) for m in self.measurements}
        if len(dts) != 1:
            raise ConfigError(f"replay: episodes have different frame intervals {sorted(dts)}")
        self.frame_dt = self.measurements[0].dt
        m0 = self.measurements[0]
        self.proxies = hand_proxy.fit_hand(m0.hand[0], m0.link_ids, m0.link_names)
        self.poses = [hand_proxy.link_poses(self.proxies, m.hand, m.link_ids, m.link_names) for m in self.measurements]
        self.solver_config = augmented_solver_config(model, extra_effects or {}, hand_proxy.shape_specs(self.proxies, model.hand_friction))
        self._fills: dict[tuple[int, int], np.ndarray] = {}
        self._static: dict[int, np.ndarray] = {}   # per episode: its static frames (fill_evidence)
        self._settled: dict[tuple, tuple] = {}
        self._drop: float | None = None     # the model's settling drop (settle_drop), once measured
        self._solver = None

    # ---- initial states --------------------------------------------------------------------------
    def set_initial(self, episode: int, frame: int, positions: np.ndarray) -> None:
        """Use known particle positions instead of the fill (a benchmark's true initial state; it
        holds for every measurement parameter set)."""
        self._fills[(episode, frame, None)] = np.asarray(positions, np.float64)
        self._settled.pop((episode, frame, None), None)

    def initial_positions(self, episode: int, frame: int, params: dict[str, Any] | None = None,
                          settle_drop: float = 0.0) -> np.ndarray:
        """The particles filled into the measured cloud of `frame`, corrected for the point
        corrections of `params` (an extrinsic offset or a depth bias moves the measured shape);
        settle_drop: cut as before settling (fill_cloud)."""
        if (episode, frame, None) in self._fills:
            return self._fills[(episode, frame, None)]
        key = (episode, frame, correction_key(params), round(float(settle_drop), 9))
        if key not in self._fills:
            m = self.measurements[episode]
            x = fill_cloud(corrected_points(m, frame, params), self.model.particle_spacing, self.floor_z,
                           offset=self.model.surface, settle_drop=settle_drop,
                           evidence=self.fill_evidence(episode, frame, params))
            if len(x) > self.model.capacity:
                raise ConfigError(f"{m.name} frame {frame}: {len(x)} particles fill the measured shape; "
                                  f"model.capacity is {self.model.capacity} (raise it or coarsen particle_spacing)")
            self._fills[key] = x
        return self._fills[key]

    def fill_evidence(self, episode: int, frame: int, params: dict[str, Any] | None = None) -> np.ndarray:
        """The points the fill's phase and column heights are judged on: every static frame's
        (the object at rest before the hand comes near: more points, the same shape) when `frame` is
        one of them, else that frame's; corrected as `params` say."""
        m = self.measurements[episode]
        static = self._static.get(episode)
        if static is None:
            from crosshand.diagnose.measured import static_frames

            static = self._static[episode] = static_frames(m)
        frames = static if frame in static else [frame]
        return np.concatenate([corrected_points(m, t, params) for t in frames])

    def _fill_key(self, episode: int, frame: int, params: dict[str, Any] | None) -> tuple:
        if (episode, frame, None) in self._fills:
            return (episode, frame, None)
        return (episode, frame, correction_key(params))

    def start_positions(self, job: Job) -> np.ndarray:
        """The particles a job starts from: the fill of its start frame, settled first (model.
        settle_time) when the job starts an episode (a measured episode begins with the object at
        rest on the table)."""
        return self.start_state(job)[0]

    def start_state(self, job: Job) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(positions [n, 3], deformation gradients [n, 3, 3] or None for F = I, Jp [n] or None)
        a job starts from."""
        if not self._settles(job):
            return self.initial_positions(job.episode, job.start, job.params), None, None
        self._settle_fills([job])
        return self._settled[self._fill_key(job.episode, job.start, job.params)]

    def _settles(self, job: Job) -> bool:
        return self.model.settle_time > 0.0 and job.start == 0

    def settle_drop(self, jobs: Sequence[Job]) -> float:
        """How far the model sinks a filled object into the floor layer while it settles [m]:
        the median over the scenes of the mean drop of each fill's top layer (one batched settle of
        the fills of `jobs`, cut with no drop). Measured on the benchmark's doughs: about 2 mm, the
        lattice's lowest particles starting half a spacing above the table (Boundary's
        EFFECTIVE_OFFSET). A fill cut from a settled measured shape without it loses its top layer
        wherever the settled top lies within that of a layer boundary."""
        if self._drop is None:
            jobs = [j for j in jobs if (j.episode, j.start, None) not in self._fills][: self.model.scenes]
            if not jobs:
                return 0.0
            xs = [self.initial_positions(j.episode, j.start, j.params) for j in jobs]
            settled = self._settle_positions(xs)
            drops = []
            for x, (y, _, _) in zip(xs, settled):
                top = x[:, 2] >= x[:, 2].max() - 0.5 * self.model.particle_spacing
                drops.append(float(np.mean(x[top, 2] - y[top, 2])))
            self._drop = max(float(np.median(drops)), 0.0)
        return self._drop

    def _settle_positions(self, xs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Settle particle sets (at most `scenes`): model.settle_time under the model's nominal
        parameters, the hand's colliders off; (x, F, Jp) of each."""
        S = self.model.scenes
        dt = float(self.model.solver.dt)
        n_sub = max(1, int(round(self.model.settle_time / dt)))
        solver = self.solver(dt)
        st = solver.empty_state()
        st.Jp[:] = type(self.solver_config.materials[self.model.material_name]).INITIAL_JP
        for b, x in enumerate(xs):
            self._load(st, b, x, True)
        self._finish_state(st)
        nominal = [Job(0, 0, 1, {})] * S
        self._set_parameters(solver, nominal)
        solver.set_state(st)
        solver.set_active("hand", np.zeros(S, bool))
        try:
            solver.step(n_sub)
        finally:
            solver.set_active("hand", np.ones(S, bool))
        got = solver.get_state()
        return [(got.x[b, :len(x)].astype(np.float64), got.F[b, :len(x)].copy(), got.Jp[b, :len(x)].copy())
                for b, x in enumerate(xs)]

    def _settle_fills(self, jobs: Sequence[Job]) -> None:
        """Settle the fills of `jobs` not settled yet (one batched solve per `scenes` of them):
        model.settle_time under the model's nominal parameters (every library effect at its off
        value, so a tilt or a swelling does not move the object before frame 0), the hand's
        colliders off; the settled positions, deformation gradients and plastic state are kept, the
        velocities are zeroed (the replay starts at rest, loaded by its own weight: restarted
        unstressed, F = I, the settled dough dropped again by 0.9 mm in its first frame)."""
        todo: dict[tuple, Job] = {}
        for j in jobs:
            if self._settles(j):
                key = self._fill_key(j.episode, j.start, j.params)
                if key not in self._settled and key not in todo:
                    todo[key] = j
        if not todo:
            return
        drop = self.settle_drop(list(todo.values()))
        items = list(todo.items())
        S = self.model.scenes
        for c in range(0, len(items), S):
            chunk = items[c:c + S]
            xs = [self.initial_positions(j.episode, j.start, j.params, settle_drop=drop) for _, j in chunk]
            for (key, _), res in zip(chunk, self._settle_positions(xs)):
                self._settled[key] = res

    def _load(self, st, b: int, x: np.ndarray, live: bool) -> None:
        n = len(x)
        st.x[b, :n] = x
        st.vol[b, :n] = self.model.particle_spacing ** 3
        st.active[b, :n] = live
        st.material[b, :n] = list(self.solver_config.materials).index(self.model.material_name)

    def _finish_state(self, st) -> None:
        st.time = 0.0
        st.substep = 0

    @property
    def floor_z(self) -> float:
        g = self.solver_config.grid
        return float(g.lo[2] + g.padding * g.dx)

    def substeps(self, dt: float) -> int:
        n = self.frame_dt / dt
        if abs(n - round(n)) > 1e-6 * n:
            raise ConfigError(f"frame interval {self.frame_dt} s is not a whole number of substeps of {dt} s")
        return int(round(n))

    def sibling(self, measurements: Sequence[Measurement]) -> "Replay":
        """A replay of other measurements of the same hand (the same link particle sets) on this
        replay's compiled engine and hand proxies: no second engine is compiled (the bootstrap's
        synthetic copies of the data). The settling drop is this replay's (a property of the
        model); fills and settled states are the sibling's own. Closing the sibling leaves the
        engine with this replay; use it while this one is idle (they share one solver)."""
        ms = list(measurements)
        if not ms:
            raise ConfigError("replay: no measured episode")
        if {round(m.dt, 9) for m in ms} != {round(self.frame_dt, 9)}:
            raise ConfigError(f"replay sibling: frame intervals {sorted({m.dt for m in ms})}, this replay's "
                              f"{self.frame_dt}")
        other = copy.copy(self)
        other.measurements = ms
        other.poses = [hand_proxy.link_poses(self.proxies, m.hand, m.link_ids, m.link_names) for m in ms]
        other._fills, other._static, other._settled = {}, {}, {}
        other._solver = self.solver()     # the current engine, at the model's dt
        other._borrowed = True
        return other

    def close(self) -> None:
        """Hand the compiled engine back to the pool (the next Replay of this model reuses it)."""
        if self._solver is not None:
            if not getattr(self, "_borrowed", False):
                self._solver.close()
            self._solver = None

    # ---- running ---------------------------------------------------------------------------------
    def solver(self, dt: float | None = None):
        from crosshand.sim.mpm.solver import Solver

        dt = float(dt or self.solver_config.dt)
        if getattr(self, "_borrowed", False) and (self._solver is None or self._solver.dt != dt):
            raise ConfigError("a sibling replay runs on its parent's solver, at its dt only")
        if self._solver is None or self._solver.dt != dt:
            # a new dt: a new Solver on the same compiled engine (dt is not compiled in; materials
            # re-derive their dt-dependent values when the engine is re-bound)
            if self._solver is not None:
                self._solver.close()
            cfg = copy.copy(self.solver_config)
            cfg.dt = dt
            self._solver = Solver(cfg, batch=self.model.scenes, n_particles=self.model.capacity)
        return self._solver

    def run(self, jobs: Sequence[Job], dt: float | None = None) -> list[np.ndarray]:
        """Predicted particle positions per job: [n_frames, n_i, 3] (frame `start` first)."""
        out: list[np.ndarray] = [None] * len(jobs)  # type: ignore[list-item]
        S = self.model.scenes
        self._settle_fills(jobs)
        order = sorted(range(len(jobs)), key=lambda i: jobs[i].n_frames)
        for c in range(0, len(order), S):
            chunk = [jobs[i] for i in order[c:c + S]]
            for i, res in zip(order[c:c + S], self._run_chunk(chunk, dt)):
                out[i] = res
        return out

    def _run_chunk(self, jobs: list[Job], dt: float | None) -> list[np.ndarray]:
        S, N = self.model.scenes, self.model.capacity
        dt = float(dt or self.model.solver.dt)
        solver = self.solver(dt)
        padded = jobs + [jobs[-1]] * (S - len(jobs))   # spare scenes: the last job without particles
        st = solver.empty_state()
        st.Jp[:] = type(self.solver_config.materials[self.model.material_name]).INITIAL_JP
        counts = []
        for b, job in enumerate(padded):
            x, F, Jp = self.start_state(job)
            counts.append(len(x))
            self._load(st, b, x, b < len(jobs))   # a spare scene costs no particle work
            if F is not None:
                st.F[b, :len(x)] = F
            if Jp is not None:
                st.Jp[b, :len(x)] = Jp
        self._finish_state(st)
        self._set_parameters(solver, padded)
        solver.set_state(st)
        hand = solver.effects["hand"]
        T = max(j.n_frames for j in jobs)
        pos = np.zeros((S, len(self.proxies), 3))
        quat = np.zeros((S, len(self.proxies), 4))
        frames = np.zeros((T, S, N, 3), np.float32)

        def poses_at(k: int) -> None:
            for b, job in enumerate(padded):
                p, q = self.poses[job.episode]
                t = min(job.start + k, len(p) - 1)
                pos[b], quat[b] = p[t], q[t]

        poses_at(0)
        hand.set_pose(pos.copy(), quat.copy())
        frames[0] = st.x
        n_sub = self.substeps(dt)
        for k in range(1, T):
            poses_at(k)
            hand.set_motion(pos.copy(), quat.copy(), self.frame_dt)
            solver.step(n_sub)
            frames[k] = solver.P.x.to_numpy()
        return [frames[:job.n_frames, b, :counts[b]].astype(np.float64) for b, job in enumerate(jobs)]

    def _set_parameters(self, solver, jobs: list[Job]) -> None:
        from crosshand.diagnose.library import base_values

        values = base_values(self.solver_config)
        keys = set(values)
        for j in jobs:
            for k in j.params:
                if not k.startswith(MEASUREMENT_PREFIX) and k not in keys:
                    raise ConfigError(f"unknown parameter {k!r}; the model's parameters: {', '.join(sorted(keys))}")
        for k, v0 in values.items():
            arr = np.stack([np.broadcast_to(np.asarray(j.params.get(k, v0), np.float64), np.shape(v0)) for j in jobs])
            solver.set_param(k, arr)


def apply_measurement(frames: np.ndarray, params: dict[str, Any], frame_dt: float) -> np.ndarray:
    """Measurement effects on predicted frames [T, n, 3]: `observe.time_offset` [s] (the cameras see
    the world at t - offset: frames interpolated, the first one held before the start)."""
    off = float(params.get("observe.time_offset", 0.0))
    if off == 0.0:
        return frames
    T = len(frames)
    s = np.clip(np.arange(T) - off / frame_dt, 0.0, T - 1)
    i0 = np.floor(s).astype(int)
    i1 = np.minimum(i0 + 1, T - 1)
    w = (s - i0)[:, None, None]
    return (1.0 - w) * frames[i0] + w * frames[i1]
