"""The worker function: simulate one work unit (up to `batch` episodes of one hand and task) and
write its episode files. The same function runs in-process (backend local) and in Ray workers.

A unit runs as one batched env rollout (scene b = episode b). Failures are isolated:
  * a scene whose observation turns non-finite fails alone (the others are written);
  * an exception from the env for the whole batch (SimulationError, StabilityError, a bug) makes
    each episode of the unit run again alone (every scene of the env replaying that one seed), so
    exactly the episodes that fail are recorded as failed, each with its seed and message.
Every episode's content depends only on its seed and the config: scenes of a batch are
independent, and a partial unit is padded with repeats of its last seed that are discarded.
"""
from __future__ import annotations

import os
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from crosshand.core.errors import ConfigError, CrosshandError
from crosshand.sim.generate.config import GenerateConfig, file_name
from crosshand.sim.generate.envs import dense_object_points, load_factory, scene_params, set_scene_params
from crosshand.sim.generate.sealed import config_text as config_text_of
from crosshand.sim.generate.sealed import sealed_seed
from crosshand.sim.generate.seeds import STREAM_ACTIONS, STREAM_OBSERVE, STREAM_PRIOR, STREAM_REOBSERVE
from crosshand.sim.generate.signal_noise import SignalNoise


@dataclass
class WorkUnit:
    hand: str
    task: str
    indices: list[int]
    seeds: list[int]


@dataclass
class EpisodeResult:
    hand: str
    task: str
    index: int
    seed: int
    ok: bool
    frames: int = 0
    seconds: float = 0.0  # this episode's share of its batch's wall time
    path: str = ""
    error: str = ""  # "<ExceptionType>: message" for failures
    contact_frames: int = 0  # frames in which any hand link touched the object (the simulator's
                             # flags, also for the real profile, whose files hold no contact)
    signal: Optional[SignalNoise] = None  # real profile: object motion vs observation noise


@dataclass
class _Rollout:
    """A batch rollout's per-scene record."""
    frames: list[Any] = field(default_factory=list)  # Observation per frame
    action_q: list[np.ndarray] = field(default_factory=list)  # [B, dof] per transition
    action_w: list[np.ndarray] = field(default_factory=list)  # [B, 7]
    primitives: list[list[dict]] = field(default_factory=list)  # per scene: [{"name", "params"}]
    bad: dict[int, str] = field(default_factory=dict)  # scene -> why it failed
    observed: Optional[list[list[Any]]] = None  # real: per scene, FrameObservation per frame
    draws: Optional[list[Any]] = None  # real: EpisodeDraws per scene
    params: dict[str, np.ndarray] = field(default_factory=dict)  # scene parameter table after setup
    signal: dict[int, Any] = field(default_factory=dict)  # real: scene -> SignalNoise (object motion vs noise)


_ENVS: "OrderedDict[tuple, Any]" = OrderedDict()  # per process: built envs (compiled kernels) for reuse
_PROFILES: dict[tuple, Any] = {}
MAX_CACHED_ENVS = 2


def _env(cfg: GenerateConfig, hand: str, task: str) -> Any:
    import json

    key = (cfg.env_factory, task, hand, cfg.batch, json.dumps(cfg.envs.get(task, {}), sort_keys=True), cfg.arch)
    if key in _ENVS:
        _ENVS.move_to_end(key)
        return _ENVS[key]
    factory, _ = load_factory(cfg.env_factory)
    env = factory(task, hand, cfg.batch, dict(cfg.envs.get(task, {})), cfg.arch)
    _ENVS[key] = env
    while len(_ENVS) > MAX_CACHED_ENVS:
        _, old = _ENVS.popitem(last=False)
        try:
            old.close()
        except Exception:
            pass
    return env


def _profile(cfg: GenerateConfig, env: Any, cfg_key: str) -> Any:
    if cfg.domain.profile != "real":
        return None
    key = (cfg_key, env.spec.embodiment)
    if key not in _PROFILES:
        from crosshand.sim.generate.measured import MeasuredProfile

        _PROFILES[key] = MeasuredProfile(cfg, env.hand)
    return _PROFILES[key]


def _finite_problem(obs: Any, b: int) -> str:
    for name in ("hand_particles", "object_particles", "qpos", "wrist_pose"):
        arr = getattr(obs, name)[b]
        if not np.all(np.isfinite(arr)):
            return f"non-finite {name} at frame {obs.step}"
    return ""


def _choose_primitives(env: Any, cfg: GenerateConfig, seeds: list[int], k: int) -> tuple[list[str], list[dict]]:
    """Primitive k of every scene: a name uniform among the wanted ones, parameters uniform in its
    bounds. Each draw has its own generator seeded by (episode seed, k), so nothing depends on the
    batch size (env.sample_primitive draws B rows; scene b keeps row 0 of a draw with its own stream)."""
    names = env.primitive_names()
    wanted = cfg.episode.primitives or names
    missing = [n for n in wanted if n not in names]
    if missing or not wanted:
        raise ConfigError(f"episode.primitives: {missing or '(none)'} not available for hand {env.spec.embodiment} "
                          f"in task {env.spec.task}; available: {names or '(the hand has no primitives for this task)'}")
    chosen = [wanted[int(np.random.default_rng([s, STREAM_ACTIONS, k, 0]).integers(len(wanted)))] for s in seeds]
    params = [env.sample_primitive(chosen[b], np.random.default_rng([s, STREAM_ACTIONS, k, 1]))[0]
              for b, s in enumerate(seeds)]
    return chosen, params


def _primitive_actions(env: Any, chosen: list[str], params: list[dict], steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Actions [steps, B, ...] with scene b executing its own primitive (one env call per name)."""
    B = len(chosen)
    q = w = None
    for name in sorted(set(chosen)):
        fill = params[chosen.index(name)]  # scenes running another primitive get valid dummy parameters
        seq = env.primitive_actions(name, [params[b] if chosen[b] == name else fill for b in range(B)], steps)
        if q is None:
            q = np.array(seq.qpos, dtype=np.float32)
            w = np.array(seq.wrist, dtype=np.float32)
        mask = np.array([c == name for c in chosen])
        q[:, mask] = np.asarray(seq.qpos)[:, mask]
        w[:, mask] = np.asarray(seq.wrist)[:, mask]
    return q, w


def _rollout(env: Any, cfg: GenerateConfig, seeds: list[int], profile: Any, live: int) -> _Rollout:
    """Reset with one seed per scene and run the episode's primitives; scenes >= live are padding
    (simulated, as the batch must be, but not observed by the cameras)."""
    from crosshand.sim.envs.base import Action

    B = len(seeds)
    rec = _Rollout(primitives=[[] for _ in range(B)])
    obs = env.reset([int(s) for s in seeds])
    if profile is not None:
        # hidden draws: keyed by the labels folder's secret, not the published seed (sealed.py)
        rec.draws = [profile.draw(sealed_seed(cfg.domain.secret, s, STREAM_PRIOR)) for s in seeds]
        keys = sorted(rec.draws[0].solver)
        if keys:
            set_scene_params(env, {k: np.stack([np.asarray(d.solver[k], np.float64) for d in rec.draws]) for k in keys})
            settle = getattr(env, "settle", None)
            if callable(settle):  # the object comes to rest under its drawn parameters before frame 0
                settle()
        obs = env.observe()
        rec.observed = [[] for _ in range(B)]
    rec.params = scene_params(env)
    dense_frames: list[list[np.ndarray]] = [[] for _ in range(B)]

    def record(o: Any) -> None:
        rec.frames.append(o)
        for b in range(B):
            if b not in rec.bad:
                why = _finite_problem(o, b)
                if why:
                    rec.bad[b] = why
        if profile is not None:  # what the cameras will see, observed after the rollout (time offsets)
            for b in range(min(B, live)):
                dense = dense_object_points(env, o, b) if cfg.domain.object_source == "dense" else o.object_particles[b]
                dense_frames[b].append(np.array(dense, np.float64))

    record(obs)
    steps = cfg.episode.steps_per_primitive
    for k in range(cfg.episode.n_primitives):
        chosen, params = _choose_primitives(env, cfg, [int(s) for s in seeds], k)
        for b in range(B):
            rec.primitives[b].append({"name": chosen[b], "params": params[b]})
        q, w = _primitive_actions(env, chosen, params, steps)
        for t in range(steps):
            rec.action_q.append(q[t])
            rec.action_w.append(w[t])
            record(env.step(Action(q[t], w[t])))
    if profile is not None:
        F = rec.frames
        for b in range(min(B, live)):
            if b in rec.bad:
                continue
            per_frame = lambda name: np.stack([np.asarray(getattr(o, name)[b]) for o in F])  # noqa: E731
            rec.observed[b] = profile.observe_episode(
                np.stack(dense_frames[b]), per_frame("qpos"), per_frame("wrist_pose"), per_frame("hand_particles"),
                rec.draws[b], np.random.default_rng(sealed_seed(cfg.domain.secret, seeds[b], STREAM_OBSERVE)),
                float(env.spec.dt))
            # frame 0 seen once more, independently: the floor of the Chamfer metric (signal_noise.py)
            again = profile.observe_episode(
                np.stack(dense_frames[b][:1]), per_frame("qpos")[:1], per_frame("wrist_pose")[:1],
                per_frame("hand_particles")[:1], rec.draws[b],
                np.random.default_rng(sealed_seed(cfg.domain.secret, seeds[b], STREAM_REOBSERVE)), float(env.spec.dt))[0]
            first = rec.observed[b][0]
            rec.signal[b] = SignalNoise.of_episode(np.stack(dense_frames[b]), first.points, first.real,
                                                   again.points, again.real)
    return rec


def _episode(env: Any, cfg: GenerateConfig, rec: _Rollout, b: int, seed: int, profile: Any) -> tuple[Any, Optional[dict]]:
    """The Episode of scene b (and its labels for the real profile)."""
    from crosshand.core.io import Episode, EpisodeMeta

    spec = env.spec
    F = rec.frames
    stack = lambda name: np.stack([np.asarray(getattr(o, name)[b]) for o in F])  # noqa: E731
    params_b = {k: np.asarray(v)[b].tolist() for k, v in rec.params.items()}
    extra, extra_static, labels = {}, {}, None
    if profile is None:
        objects = stack("object_particles")
        contact = stack("contact").astype(bool)
        params: dict[str, Any] = {"scene": params_b, "primitives": rec.primitives[b]}
        has_corr, domain = bool(spec.has_correspondence), "sim"
        config_text = config_text_of(cfg)
    else:
        from crosshand.sim.generate.measured import fill_hidden_frames

        seen = rec.observed[b]
        objects = np.stack([f.points for f in seen])
        real = np.stack([f.real for f in seen])
        if not real.any():
            raise ValueError("the cameras never saw the object (every frame fully occluded or outside the views)")
        fill_hidden_frames(objects, real)
        extra = {"object_visible": real, "object_measured_count": np.array([f.n_measured for f in seen], np.int32),
                 "camera_point_count": np.stack([f.per_camera for f in seen]).astype(np.int32)}
        extra_static = profile.extra_static()
        contact = np.zeros((len(F), len(spec.link_names)), dtype=bool)
        params = {**profile.public_params(), "primitives": rec.primitives[b]}
        has_corr, domain = False, "real"
        config_text = config_text_of(cfg, cfg.domain.hide)
        labels = {**rec.draws[b].labels(), "scene_params": params_b, "config": config_text_of(cfg),
                  "seed": int(seed)}
    meta = EpisodeMeta(dt=float(spec.dt), domain=domain, embodiment=spec.embodiment, task=spec.task,
                       link_names=list(spec.link_names), joint_names=list(spec.joint_names), seed=int(seed),
                       config=config_text, params=params, has_correspondence=has_corr,
                       qpos_action="target", wrist_action="pose")
    ep = Episode(meta=meta, hand_particles=stack("hand_particles"),
                 hand_link_ids=np.asarray(spec.hand_link_ids, np.int32), hand_qpos=stack("qpos"),
                 wrist_pose=stack("wrist_pose"), object_particles=objects,
                 action_qpos=np.stack([a[b] for a in rec.action_q]), action_wrist=np.stack([a[b] for a in rec.action_w]),
                 contact=contact, extra=extra, extra_static=extra_static)
    return ep, labels


def labels_dir(cfg: GenerateConfig) -> str:
    return cfg.domain.labels or (cfg.out.rstrip("/\\") + "_labels")


def _write(cfg: GenerateConfig, unit: WorkUnit, env: Any, rec: _Rollout, slots: list[int], t0: float,
           profile: Any) -> list[EpisodeResult]:
    from crosshand.core.io import episode_path, write_episode, write_labels

    out = []
    share = (time.perf_counter() - t0) / max(1, len(slots))
    for b in slots:
        index, seed = unit.indices[b], unit.seeds[b]
        res = EpisodeResult(unit.hand, unit.task, index, seed, ok=False, seconds=share)
        if b in rec.bad:
            res.error = f"SimulationError: {rec.bad[b]}"
            out.append(res)
            continue
        path = episode_path(cfg.out, file_name(unit.hand), unit.task, index)
        try:
            ep, labels = _episode(env, cfg, rec, b, seed, profile)
            if labels is not None:  # labels first: an episode file never exists without its labels
                write_labels(labels_dir(cfg), path, labels)
            write_episode(path, ep, compression=cfg.compression)
        except Exception as e:
            res.error = f"{type(e).__name__}: {e}"
            out.append(res)
            continue
        res.ok, res.frames, res.path = True, ep.n_frames, str(path)
        res.contact_frames = int(sum(bool(np.any(o.contact[b])) for o in rec.frames))
        res.signal = rec.signal.get(b)
        out.append(res)
    return out


def _describe(e: BaseException) -> str:
    if isinstance(e, CrosshandError):
        return f"{type(e).__name__}: {e}"
    tb = traceback.extract_tb(e.__traceback__)
    where = f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno})" if tb else ""
    return f"{type(e).__name__}: {e}{where}"


def run_unit(unit: WorkUnit, cfg: GenerateConfig, cfg_key: str = "") -> list[EpisodeResult]:
    """Simulate and write every episode of `unit`; never raises for a failing episode."""
    env = _env(cfg, unit.hand, unit.task)
    profile = _profile(cfg, env, cfg_key)
    n = len(unit.indices)
    B = cfg.batch
    if n > B:
        raise ValueError(f"work unit of {n} episodes for an env of {B} scenes")
    seeds = list(unit.seeds) + [unit.seeds[-1]] * (B - n)  # pad a partial unit with a discarded repeat
    t0 = time.perf_counter()
    try:
        rec = _rollout(env, cfg, seeds, profile, live=n)
        return _write(cfg, unit, env, rec, list(range(n)), t0, profile)
    except ConfigError:
        raise  # bad input: every unit would fail the same way; stop the run with the message
    except Exception as e:
        if n == 1 and B == 1:
            return [EpisodeResult(unit.hand, unit.task, unit.indices[0], unit.seeds[0], ok=False,
                                  seconds=time.perf_counter() - t0, error=_describe(e))]
        batch_error = e
    # isolate: each episode alone (all scenes replay its seed; scene 0 is kept)
    results = []
    for i in range(n):
        one = WorkUnit(unit.hand, unit.task, [unit.indices[i]], [unit.seeds[i]])
        t1 = time.perf_counter()
        try:
            rec = _rollout(env, cfg, [one.seeds[0]] * B, profile, live=1)
            results += _write(cfg, one, env, rec, [0], t1, profile)
        except ConfigError:
            raise
        except Exception as e:
            results.append(EpisodeResult(one.hand, one.task, one.indices[0], one.seeds[0], ok=False,
                                         seconds=time.perf_counter() - t1, error=_describe(e)))
    del batch_error
    return results
