"""The world-model leg: is a learned model's error a learning error or missing physics?

Three comparisons on the same measured episodes, from the same initial particles (the replay's
settled fill of the first frame) under the same measured hand motion:

    world model vs measurement   the learned model's rollout, scored like the simulator's replay
                                 (signed distance of every measured point to the predicted surface,
                                 Huber loss in noise-floor units, mean per episode)
    simulator vs measurement     the replay of the simulator model (e.g. with the accepted effect)
    world model vs simulator     RMS distance between the two predictions, particle by particle
                                 (they start from the same particles, so they correspond), over the
                                 noise floor

Reading (DIAGNOSE.md): the simulator near the noise floor and the world model far above it, and far
from the simulator: a learning error (the simulator is right, the network did not learn it). Both
far above the floor and close to each other: missing physics (they are wrong alike; retrain on data
regenerated with the effect). `regenerate` writes that data: the measured hand motions replayed
through the simulator with the accepted effect, as simulated episodes with correspondences.

The fine-tuning itself is learn's training on the regenerated episodes, warm-started from the
world model's checkpoint: `crosshand train ... init_from=<checkpoint>` (docs/diagnose.md has the
loop, measured).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crosshand.diagnose import residuals as rs
from crosshand.diagnose.measured import Measurement
from crosshand.diagnose.replay import Job, Replay

LEARNING_RATIO = 2.0   # a model counts as "far" from another (or the floor) beyond this many x


@dataclass
class ThreeWay:
    world_model_loss: list[float]     # per episode: mean squared Huber residual / floor^2
    simulator_loss: list[float]
    world_model_vs_simulator: list[float]   # per episode: RMS particle distance / floor
    verdict: str

    def to_json(self) -> dict[str, Any]:
        return {"world_model_vs_measurement": self.world_model_loss, "simulator_vs_measurement": self.simulator_loss,
                "world_model_vs_simulator": self.world_model_vs_simulator, "verdict": self.verdict}


def episode_loss(m: Measurement, pred: np.ndarray, sigma: float, spacing: float, offset: float) -> float:
    """Mean squared Huber residual (threshold 3 floors) over the frames after the first, in floor
    units: the measure of Evaluator.episode_losses, for any predicted particles [T, n, 3]."""
    c = 3.0 * sigma
    r = [rs.huber_residual(rs.signed_distance(m.points(t), pred[t], spacing, offset), c) / sigma
         for t in range(1, m.n_frames)]
    return float(np.mean(np.concatenate(r) ** 2))


def verdict(wm_loss: float, sim_loss: float, gap: float, floor_loss: float = 1.0) -> str:
    """The reading of the three numbers (losses in floor^2 units, the gap in floor units)."""
    wm_far = wm_loss > LEARNING_RATIO * floor_loss
    sim_far = sim_loss > LEARNING_RATIO * floor_loss
    if not wm_far and not sim_far:
        return "both within the noise floor: nothing to learn or add"
    if wm_far and not sim_far:
        return "learning error: the simulator explains the measurements, the world model does not (retrain it)"
    if sim_far and gap <= LEARNING_RATIO:
        return ("missing physics: the world model and the simulator are wrong alike (add the effect, "
                "regenerate the data, retrain)")
    if sim_far and wm_loss < sim_loss / LEARNING_RATIO:
        return "the world model explains the measurements better than the simulator (it learned what the simulator lacks)"
    return "both wrong, differently: missing physics and a learning error together"


def three_way_from_predictions(measurements: Sequence[Measurement], sim: Sequence[np.ndarray],
                               wm: Sequence[np.ndarray], sigma: float, spacing: float, offset: float) -> ThreeWay:
    """The three comparisons from predicted particles [T, n, 3] per episode (same initial particles)."""
    wl, sl, gap = [], [], []
    for m, s, w in zip(measurements, sim, wm):
        if s.shape != w.shape:
            raise ValueError(f"{m.name}: simulator and world-model predictions differ in shape {s.shape} vs {w.shape}")
        wl.append(episode_loss(m, w, sigma, spacing, offset))
        sl.append(episode_loss(m, s, sigma, spacing, offset))
        gap.append(float(np.sqrt(np.mean(np.sum((w[1:] - s[1:]) ** 2, axis=-1))) / sigma))
    return ThreeWay(wl, sl, gap, verdict(float(np.mean(wl)), float(np.mean(sl)), float(np.mean(gap))))


def world_model_rollout(wm: Any, x0: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """A world model's open-loop rollout [T, n, 3] from particles x0 [n, 3] under the measured hand
    particles hand [T, Ne, 3] (actions: their displacements frame to frame); frame 0 is x0."""
    import torch

    p = next(wm.parameters())
    obj = torch.as_tensor(x0, dtype=p.dtype, device=p.device)
    h = torch.as_tensor(hand, dtype=p.dtype, device=p.device)
    disps = (h[1:] - h[:-1])[None]                      # [1, T-1, Ne, 3]
    out = wm.rollout_samples(obj, h[0], disps)[0]       # [T-1, n, 3]
    return np.concatenate([x0[None], out.detach().cpu().double().numpy()])


def three_way(replay: Replay, params: dict[str, Any], wm: Any, episodes: Sequence[int], sigma: float) -> ThreeWay:
    """Simulator (`params` on the replay's model) and world model `wm` on the measured `episodes`."""
    jobs = [Job(e, 0, replay.measurements[e].n_frames, params) for e in episodes]
    sim = replay.run(jobs)
    wm_preds = [world_model_rollout(wm, s[0], replay.measurements[e].hand) for s, e in zip(sim, episodes)]
    return three_way_from_predictions([replay.measurements[e] for e in episodes], sim, wm_preds, sigma,
                                      replay.model.particle_spacing, replay.model.surface)


def regenerate(replay: Replay, params: dict[str, Any], episodes: Sequence[int], out: Path,
               embodiment: str = "measured") -> list[Path]:
    """The measured hand motions replayed through the simulator with `params` (the model with the
    accepted effect), written as simulated episodes (domain=sim, correspondences) for retraining."""
    from crosshand.core.io import write_episode

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [Job(e, 0, replay.measurements[e].n_frames, params) for e in episodes]
    paths = []
    for e, x in zip(episodes, replay.run(jobs)):
        m = replay.measurements[e]
        path = out / f"{m.name}_regenerated.h5"
        write_episode(path, simulated_episode(m, x, params, embodiment))
        paths.append(path)
    return paths


def simulated_episode(m: Measurement, x: np.ndarray, params: dict[str, Any], embodiment: str = "measured"):
    """A simulated episode (h5 schema) of predicted object particles x [T, n, 3] under the measured
    hand of `m`: what a world model trains on (correspondences: the particles keep their order)."""
    from crosshand.core.io import Episode, EpisodeMeta

    T = len(x)
    if T != m.n_frames:
        raise ValueError(f"{m.name}: {T} predicted frames for {m.n_frames} measured ones")
    ident = np.tile(np.array([0, 0, 0, 1, 0, 0, 0], np.float32), (T, 1))
    meta = EpisodeMeta(dt=m.dt, domain="sim", embodiment=embodiment, task="plasticine",
                       link_names=list(m.link_names), joint_names=[], seed=-1,
                       params={"regenerated_from": m.name,
                               "model_params": {k: (list(v) if isinstance(v, (tuple, list, np.ndarray)) else v)
                                                for k, v in params.items()}},
                       has_correspondence=True)
    return Episode(meta=meta, hand_particles=m.hand.astype(np.float32), hand_link_ids=np.asarray(m.link_ids, np.int32),
                   hand_qpos=np.zeros((T, 0), np.float32), wrist_pose=ident,
                   object_particles=np.asarray(x, np.float32), action_qpos=np.zeros((T - 1, 0), np.float32),
                   action_wrist=ident[1:], contact=np.zeros((T, len(m.link_names)), bool))
