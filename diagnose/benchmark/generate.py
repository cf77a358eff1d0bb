"""Sealed hidden-effect datasets from the project's own simulator.

A dataset is a few measured episodes (mixed action families and speeds, one dough and one world)
made by a "true" model: the benchmark's base model with base material parameters drawn from a
prior and zero, one or two hidden library effects, or one out-of-library plug-in effect, at a
strength that moves particles by about `level` x the sensor noise. The episodes are seen through
virtual depth cameras (crosshand.sim.observe: partial views, occlusion by the hand, depth noise,
outliers, resampling without correspondences) and written in the h5 schema with domain=real; the
truth (effects, parameters, the true model) goes to a separate labels folder, read only by scoring.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.diagnose import library as lib
from crosshand.diagnose.benchmark import probe
from crosshand.diagnose.measured import Measurement
from crosshand.diagnose.model import DiagnosisModel
from crosshand.diagnose.replay import Job, Replay


@dataclass
class RigConfig:
    """Virtual depth rig of the benchmark (small images: CPU-friendly)."""
    n_cameras: int = 4
    distance: float = 0.3
    elevation_deg: float = 50.0
    width: int = 128
    height: int = 96
    fx: float = 110.0
    count: int = 200
    sigma: float = 8e-4          # depth noise [m] (depth-independent)
    outlier_fraction: float = 0.002
    dropout: float = 0.02

    def observer(self):
        from crosshand.sim.observe import DepthNoise
        from crosshand.sim.observe.camera import Intrinsics
        from crosshand.sim.observe.observer import DepthObserver, ObserverConfig, ring_cameras

        cams = ring_cameras(self.n_cameras, self.distance, self.elevation_deg, target=(0.0, 0.0, 0.01),
                            intrinsics=Intrinsics(width=self.width, height=self.height, fx=self.fx, fy=self.fx))
        noise = DepthNoise(sigma_a=self.sigma, sigma_b=0.0, outlier_fraction=self.outlier_fraction,
                           outlier_range=0.01, dropout=self.dropout)
        return DepthObserver(ObserverConfig(cameras=cams, surface_radius=0.0045, hand_occlusion="particles",
                                            hand_particle_radius=0.002, noise=noise,
                                            count=self.count, voxel=0.002,
                                            workspace_lo=[-0.1, -0.1, 0.0005], workspace_hi=[0.1, 0.1, 0.1]))


@dataclass
class DatasetSpec:
    name: str
    seed: int
    hidden: list[tuple[str, float]] = field(default_factory=list)   # (library candidate, level x noise)
    outside: str | None = None                                      # out-of-library effect key
    outside_level: float = 0.0
    families: list[str] = field(default_factory=lambda: list(probe.FAMILIES[:4]))
    n_frames: int = 16
    rest: int = 3


@dataclass
class BenchPrior:
    """Base material parameters of a true world, log-uniform around the model's nominal values."""
    E: tuple[float, float] = (0.8, 1.25)            # factors on the model's E
    yield_stress: tuple[float, float] = (0.8, 1.25)  # factors on the model's yield stress

    def draw(self, model: DiagnosisModel, rng: np.random.Generator) -> dict[str, float]:
        m = model.solver.materials[model.material_name]
        name = model.material_name
        out = {}
        for p, (lo, hi) in (("E", self.E), ("yield_stress", self.yield_stress)):
            out[f"{name}.{p}"] = float(getattr(m, p) * np.exp(rng.uniform(np.log(lo), np.log(hi))))
        return out


def episode_worlds(spec: DatasetSpec, rng: np.random.Generator) -> list[dict[str, Any]]:
    out = []
    for k, fam in enumerate(spec.families):
        dough = probe.Dough(half=(float(rng.uniform(0.016, 0.02)), float(rng.uniform(0.016, 0.02))),
                            height=float(rng.uniform(0.02, 0.025)))
        speed = float(rng.choice([0.7, 1.0, 1.4]))
        centres = probe.trajectory(fam, dough, spec.n_frames, spec.rest, speed, rng)
        out.append({"family": fam, "speed": speed, "dough": dough, "centres": centres})
    return out


def _placeholder(name: str, hand: np.ndarray, ids: np.ndarray, dt: float) -> Measurement:
    T = len(hand)
    return Measurement(name, dt, np.zeros((T, 8, 3)), np.ones((T, 8), bool), hand, ids, list(probe.LINKS),
                       False, {}, np.zeros((0, 3)))


def simulate_worlds(model: DiagnosisModel, worlds: list[dict], frame_dt: float, params: list[dict[str, Any]],
                    extra_effects: dict | None = None) -> tuple[Replay, list[list[np.ndarray]]]:
    """True particle trajectories: for each parameter set, [T, n, 3] per world (one batched run)."""
    ms = []
    for k, w in enumerate(worlds):
        hand, ids = probe.hand_particles(w["centres"])
        ms.append(_placeholder(f"world{k}", hand, ids, frame_dt))
    rp = Replay(model, ms, extra_effects=extra_effects)
    for k, w in enumerate(worlds):
        rp.set_initial(k, 0, w["dough"].lattice(model.particle_spacing))
    jobs = [Job(k, 0, len(w["centres"]), p) for p in params for k, w in enumerate(worlds)]
    preds = rp.run(jobs)
    rp.close()
    n = len(worlds)
    return rp, [preds[i * n:(i + 1) * n] for i in range(len(params))]


def displacement(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    """How far an effect moves particles: the 90th percentile over particles of the largest
    displacement over frames, pooled over the episodes [m]."""
    per = [np.linalg.norm(x - y, axis=-1).max(axis=0) for x, y in zip(a, b)]
    return float(np.percentile(np.concatenate(per), 90))


def shifted(frames: np.ndarray, offset: float, dt: float) -> np.ndarray:
    from crosshand.diagnose.replay import apply_measurement

    return apply_measurement(frames, {"observe.time_offset": offset}, dt)


RIG_EFFECTS = ("extrinsic_offset", "depth_bias")   # errors of the depth rig, made by the observer


def outside_parameter(name: str) -> str:
    """The parameter of an out-of-library effect (its off value is 0)."""
    from crosshand.diagnose.benchmark.hidden_effects import OUT_OF_LIBRARY

    return OUT_OF_LIBRARY[name][1]


def _outside_effect(key: str):
    from crosshand.diagnose.benchmark import hidden_effects  # noqa: F401  (registers the plug-ins)
    from crosshand.sim.effects import effect_class

    return effect_class(key)(rate=0.0)


def write_dataset(model: DiagnosisModel, spec: DatasetSpec, strengths: dict[tuple[str, float], Any],
                  out: Path, labels: Path, rig: RigConfig, frame_dt: float, prior: BenchPrior) -> dict[str, Any]:
    """Simulate, observe and write one dataset; returns its label (also written under `labels`).

    strengths: (effect, level) -> strength.Strength (or a bare value). A hidden library value the
    diagnosis could not bracket (strength.check_inside) is refused before anything is simulated.
    The label's `levels` say, per hidden effect, the level asked, the strength, the level it
    reached on the calibration's reference worlds and why it was capped (if it was), and the level
    it reaches on this dataset's own episodes (the true model against the same model without the
    hidden effects, the same displacement measure)."""
    from crosshand.core.io import Episode, EpisodeMeta, write_episode, write_labels
    from crosshand.diagnose.benchmark.strength import Strength, check_inside

    def strength_of(key: tuple[str, float]) -> Strength:
        v = strengths[key]
        return v if isinstance(v, Strength) else Strength(float(v), float(key[1]), None)

    rng = np.random.default_rng([spec.seed, 11])
    worlds = episode_worlds(spec, rng)
    base = prior.draw(model, rng)
    params: dict[str, Any] = dict(base)
    cands = {c.name: c for c in lib.library(model)}
    time_offset = 0.0
    rig_errors: dict[str, Any] = {}   # observe.extrinsic_offset / observe.depth_bias: made by the rig
    hidden_values = {}
    levels: dict[str, dict[str, Any]] = {}
    for name, level in spec.hidden:
        st = strength_of((name, level))
        s = st.value
        levels[name] = {"asked": float(level), **st.to_json()}
        c = cands[name]
        th = c.off.astype(float).copy()
        th[0] = s
        if name == "gravity_tilt":  # a random azimuth of the same tilt angle
            phi = rng.uniform(0, 2 * np.pi)
            th = np.array([s * np.cos(phi), s * np.sin(phi)])
        if name == "extrinsic_offset":  # a random direction of the same magnitude
            u = rng.normal(size=3)
            th = s * u / np.linalg.norm(u)
        check_inside(c, th)
        hidden_values[name] = th.tolist()
        if name == "time_offset":
            time_offset = float(s)
        elif name in RIG_EFFECTS:
            rig_errors.update(c.apply(th, {}))
        else:
            params.update(c.apply(th, params))
    extra = None
    if spec.outside:
        from crosshand.diagnose.benchmark.hidden_effects import OUT_OF_LIBRARY

        key, pname, _, _ = OUT_OF_LIBRARY[spec.outside]
        extra = {spec.outside: _outside_effect(key)}
        st = strength_of((spec.outside, spec.outside_level))
        params[pname] = st.value
        levels[spec.outside] = {"asked": float(spec.outside_level), **st.to_json()}
        hidden_values[spec.outside] = [params[pname]]
    # the true worlds, and beside them (one batched run) the same worlds without the hidden
    # effects, for the level this dataset's own episodes reach
    without = dict(base, **({outside_parameter(spec.outside): 0.0} if spec.outside else {}))
    moved = params != without
    _, traj = simulate_worlds(model, worlds, frame_dt, [params, without] if moved else [params], extra)
    own = displacement(traj[0], traj[1]) if moved else 0.0
    if time_offset:
        own = max(own, displacement([shifted(x, time_offset, frame_dt) for x in traj[0]], traj[0]))
    for v in levels.values():
        # every hidden effect together (a two-effect dataset: both); a rig error moves the cloud by its magnitude
        v["reached_own_worlds"] = float(own / rig.sigma) if (moved or time_offset) else None
    observer = rig.observer()
    noise, cam_offsets = None, None
    if "observe.depth_bias" in rig_errors:
        import copy

        noise = copy.deepcopy(observer.cfg.noise)
        noise.bias = float(rig_errors["observe.depth_bias"])
    if "observe.extrinsic_offset" in rig_errors:
        from crosshand.sim.observe.observer import extrinsic_offset

        # every camera moved by -d (true = offset @ nominal): back-projected with the nominal
        # poses, the cloud lands displaced by +d, the diagnosis's "cloud offset"
        d = np.asarray(rig_errors["observe.extrinsic_offset"], float)
        cam_offsets = [extrinsic_offset(-d, (0.0, 0.0, 0.0))] * len(observer.cameras)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for k, (w, x) in enumerate(zip(worlds, traj[0])):
        hand, ids = probe.hand_particles(w["centres"])
        seen = shifted(x, time_offset, frame_dt) if time_offset else x
        seen_hand = shifted(hand, time_offset, frame_dt) if time_offset else hand
        orng = np.random.default_rng([spec.seed, 13, k])
        obs = [observer.observe(seen[t], orng, hand_points=seen_hand[t], camera_offsets=cam_offsets, noise=noise)
               for t in range(len(x))]
        clouds = np.stack([o.points for o in obs]).astype(np.float32)
        real = np.stack([o.real for o in obs])
        T = len(x)
        meta = EpisodeMeta(dt=frame_dt, domain="real", embodiment="probe2", task="plasticine",
                           link_names=list(probe.LINKS), joint_names=["a_x", "a_y", "a_z", "b_x", "b_y", "b_z"],
                           seed=-1, params={"contact": "unknown", "sensor": {"sigma_a": rig.sigma, "sigma_b": 0.0}},
                           has_correspondence=False)
        qpos = w["centres"].reshape(T, 6).astype(np.float32)
        ep = Episode(meta=meta, hand_particles=hand.astype(np.float32), hand_link_ids=ids, hand_qpos=qpos,
                     wrist_pose=np.tile(np.array([0, 0, 0, 1, 0, 0, 0], np.float32), (T, 1)),
                     object_particles=clouds, action_qpos=qpos[1:], action_wrist=np.tile(
                         np.array([0, 0, 0, 1, 0, 0, 0], np.float32), (T - 1, 1)),
                     contact=np.zeros((T, 2), bool), extra={"object_visible": real},
                     extra_static={"camera_extrinsics": observer.extrinsics.astype(np.float32),
                                   "camera_intrinsics": observer.intrinsics.astype(np.float32)})
        path = out / f"{spec.name}_ep{k:02d}.h5"
        write_episode(path, ep)
        files.append(path)
        write_labels(labels, path, {"family": w["family"], "speed": w["speed"]})
    label = {"name": spec.name, "hidden": [[n, lv] for n, lv in spec.hidden], "outside": spec.outside,
             "values": hidden_values, "levels": levels, "base": base, "time_offset": time_offset,
             "true_params": {k: (list(v) if isinstance(v, (tuple, list, np.ndarray)) else v)
                             for k, v in {**params, **rig_errors}.items()},
             "families": [w["family"] for w in worlds], "files": [p.name for p in files]}
    labels.mkdir(parents=True, exist_ok=True)
    from crosshand.core.atomic import write_bytes_atomic

    write_bytes_atomic(labels / f"{spec.name}.truth.json", json.dumps(label, indent=1, default=float).encode())
    return label


def check_sealed(data_dir: Path, labels_dir: Path) -> None:
    if Path(labels_dir).resolve() == Path(data_dir).resolve() or Path(data_dir).resolve() in Path(labels_dir).resolve().parents:
        raise ConfigError("benchmark labels must live outside the data folder")
