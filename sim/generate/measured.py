"""The measured (`real`) domain profile: a stand-in for human captures until real ones are recorded.

Per episode, from its seed:
  * material and effect parameters drawn from `domain.prior` (a prior that differs from the
    simulated defaults: the sim-to-real gap), set on that scene only (`env.solver.set_param`);
  * sensor parameters drawn from the same prior under `observe.`:
        observe.noise.<field>               a DepthNoise field (sigma_a, sigma_b, bias, outlier_fraction, ...)
        observe.camera_offset.translation   m: each camera's true position is off its calibration by
                                            this distance, in a random direction per camera
        observe.camera_offset.rotation      rad: likewise a rotation about a random axis per camera
        observe.time_offset                 s: the cameras' clock is behind the joint encoders' by
                                            this much (latency; off value 0): the cloud stamped at
                                            frame k shows the world at t_k - offset, interpolated
                                            between simulated frames and held at the first/last
  * the object seen through the calibrated depth rig (crosshand.sim.observe): partial views, occlusion by
    the hand (its link meshes posed by FK of the measured joints), noise, outliers, resampled to a
    fixed count every frame (has_correspondence = False, extra/object_visible marks repeats).
Every drawn value goes to the label file (crosshand.core.io labels), never into the data file. The data file
says what a real capture would know: the calibration (extra/camera_*), the sensor's nominal noise
model, the hand's measured joints; contact is not measured (all false, params.contact = unknown).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Optional

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.sim.generate import prior as prior_mod
from crosshand.sim.generate.config import GenerateConfig
from crosshand.sim.observe import DepthNoise, DepthObserver, FrameObservation, extrinsic_offset

NOISE_KEYS = tuple(f"observe.noise.{f.name}" for f in fields(DepthNoise))
OFFSET_KEYS = ("observe.camera_offset.translation", "observe.camera_offset.rotation")
TIME_OFFSET_KEY = "observe.time_offset"
SENSOR_KEYS = NOISE_KEYS + OFFSET_KEYS + (TIME_OFFSET_KEY,)


def check_observe_keys(prior_keys: list[str]) -> None:
    bad = [k for k in prior_keys if k.startswith("observe.") and k not in SENSOR_KEYS]
    if bad:
        raise ConfigError(f"domain.prior: {bad} are not sensor parameters; known: {', '.join(SENSOR_KEYS)}")


def shifted_frames(n_frames: int, dt: float, offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each frame k, the simulated frames (i0, i1) and weight w in [0, 1] such that the world at
    t_k - offset is (1 - w) frame i0 + w frame i1; times outside the episode hold its end frames."""
    s = np.clip(np.arange(n_frames) - float(offset) / float(dt), 0.0, n_frames - 1)
    i0 = np.floor(s).astype(int)
    i1 = np.minimum(i0 + 1, n_frames - 1)
    return i0, i1, s - i0


def interpolate_frames(frames: np.ndarray, i0: np.ndarray, i1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[T, ...] per-frame arrays (points with correspondences, joint positions) at the shifted times."""
    frames = np.asarray(frames, np.float64)
    shape = (-1,) + (1,) * (frames.ndim - 1)
    return (1.0 - w.reshape(shape)) * frames[i0] + w.reshape(shape) * frames[i1]


def interpolate_poses(poses: np.ndarray, i0: np.ndarray, i1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[T, 7] xyz + wxyz poses at the shifted times (position lerp, rotation slerp)."""
    from crosshand.core.frames import quat_slerp

    poses = np.asarray(poses, np.float64)
    out = interpolate_frames(poses, i0, i1, w)
    out[:, 3:] = quat_slerp(poses[i0, 3:], poses[i1, 3:], w[:, None])
    return out


@dataclass
class EpisodeDraws:
    """Everything hidden about one measured episode."""
    solver: dict[str, Any]  # '<instance>.<param>' -> value for this scene
    noise: DepthNoise
    camera_offsets: np.ndarray  # [n_cam, 4, 4] true = offset @ nominal
    camera_offset_vectors: np.ndarray  # [n_cam, 6] translation (m) + rotation vector (rad)
    raw: dict[str, Any]  # the prior draws as drawn
    time_offset: float = 0.0  # [s] camera clock behind the encoders (observe.time_offset)

    def labels(self) -> dict[str, Any]:
        return {"prior_draws": self.raw, "solver_params": self.solver,
                "noise": {f.name: getattr(self.noise, f.name) for f in fields(self.noise)},
                "camera_offsets": self.camera_offset_vectors, "time_offset": self.time_offset}


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class MeasuredProfile:
    """Draws, observes and describes episodes of the measured domain for one hand."""

    def __init__(self, cfg: GenerateConfig, hand: Any):
        self.cfg = cfg
        self.domain = cfg.domain
        check_observe_keys(list(self.domain.prior))
        self.observer = DepthObserver(self.domain.observe)
        self.hand_mesh = None
        if self.domain.observe.hand_occlusion == "mesh":
            from crosshand.sim.observe.hand_mesh import HandMesh

            self.hand_mesh = HandMesh(hand)

    @property
    def n_cameras(self) -> int:
        return len(self.observer.cameras)

    def draw(self, seed: int) -> EpisodeDraws:
        raw = prior_mod.draw(self.domain.prior, seed)
        solver = {k: v for k, v in raw.items() if not k.startswith("observe.")}
        noise_over = {k.split(".", 2)[2]: v for k, v in raw.items() if k in NOISE_KEYS}
        noise = replace(self.domain.observe.noise, **noise_over)
        noise.validate("domain.prior observe.noise")
        rng = np.random.default_rng([int(seed), 7, 1])  # directions of the calibration errors
        trans = float(raw.get(OFFSET_KEYS[0], 0.0))
        rot = float(raw.get(OFFSET_KEYS[1], 0.0))
        vec = np.zeros((self.n_cameras, 6))
        mats = np.zeros((self.n_cameras, 4, 4))
        for k in range(self.n_cameras):
            vec[k, :3] = trans * _random_unit(rng) if trans else 0.0
            vec[k, 3:] = rot * _random_unit(rng) if rot else 0.0
            mats[k] = extrinsic_offset(vec[k, :3], vec[k, 3:])
        return EpisodeDraws(solver, noise, mats, vec, raw, float(raw.get(TIME_OFFSET_KEY, 0.0)))

    def hand_meshes(self, qpos: np.ndarray, wrist: np.ndarray) -> Optional[list[tuple[np.ndarray, np.ndarray]]]:
        """Per scene (vertices, faces) of the hand posed at measured qpos [B, dof], wrist [B, 7]."""
        if self.hand_mesh is None:
            return None
        T = self.hand_mesh.link_poses(qpos, wrist)  # [B, L, 4, 4]
        return [(self.hand_mesh.vertices_from_poses(T[b]), self.hand_mesh.faces) for b in range(len(T))]

    def observe(self, dense: np.ndarray, draws: EpisodeDraws, rng: np.random.Generator,
                hand_mesh: Optional[tuple[np.ndarray, np.ndarray]], hand_points: np.ndarray) -> FrameObservation:
        return self.observer.observe(dense, rng, hand_mesh=hand_mesh, hand_points=hand_points,
                                     camera_offsets=list(draws.camera_offsets), noise=draws.noise)

    def observe_episode(self, dense: np.ndarray, qpos: np.ndarray, wrist: np.ndarray, hand_points: np.ndarray,
                        draws: EpisodeDraws, rng: np.random.Generator, dt: float) -> list[FrameObservation]:
        """One scene's whole episode through the cameras: dense object points [T, N, 3] (MPM
        particles keep their identity, so they interpolate), measured joints [T, dof], wrist [T, 7]
        and hand particles [T, Ne, 3] per simulated frame; each frame is seen at its time minus
        the drawn time offset (the hand that occludes it too). rng draws in frame order."""
        T = len(dense)
        i0, i1, w = shifted_frames(T, dt, draws.time_offset)
        if draws.time_offset != 0.0:
            dense = interpolate_frames(dense, i0, i1, w)
            qpos = interpolate_frames(qpos, i0, i1, w)
            wrist = interpolate_poses(wrist, i0, i1, w)
            hand_points = interpolate_frames(hand_points, i0, i1, w)
        meshes = self.hand_meshes(np.asarray(qpos), np.asarray(wrist))
        return [self.observe(dense[t], draws, rng, meshes[t] if meshes else None, hand_points[t]) for t in range(T)]

    def public_params(self) -> dict[str, Any]:
        n = self.domain.observe.noise
        return {"contact": "unknown",
                "sensor": {"model": "depth z + N(0, (sigma_a + sigma_b z^2)^2), nominal datasheet values",
                           "sigma_a": n.sigma_a, "sigma_b": n.sigma_b, "count": self.domain.observe.count,
                           "cameras": [c.name for c in self.domain.observe.cameras]}}

    def extra_static(self) -> dict[str, np.ndarray]:
        return {"camera_intrinsics": self.observer.intrinsics.astype(np.float32),
                "camera_extrinsics": self.observer.extrinsics.astype(np.float32)}


def fill_hidden_frames(clouds: np.ndarray, real: np.ndarray) -> None:
    """Frames where the object was not seen at all get the nearest seen frame's cloud (in place),
    all marked not real; if no frame saw it, the clouds stay as they are (zeros)."""
    seen = np.flatnonzero(real.any(axis=1))
    if len(seen) == 0 or len(seen) == len(real):
        return
    for t in np.flatnonzero(~real.any(axis=1)):
        src = seen[np.argmin(np.abs(seen - t))]
        clouds[t] = clouds[src]
