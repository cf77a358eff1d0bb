"""Simple-physics predictors a learned world model must beat, on the same windows and rollouts.

All three see what the model sees (the object at t and before, the hand at t and its recorded
displacement dX^(e)_t to t+1) and predict the object at t+1, t+2, ...:

* ``nothing_moves``: X_{t+k} = X_t.
* ``constant_velocity``: X_{t+k} = X_t + k v_t with v_t = X_t - X_{t-1} per particle (simulated data,
  where particle i is the same material point in every frame) or the centroid's displacement for
  every point (measured clouds, resampled per frame); v_0 = 0 (no earlier frame).
* ``follows_hand``: the object moves with the hand where the hand touches it. A hand particle is in
  contact when its next position X^(e)_t + dX^(e)_t lies within ``contact_distance`` of an object
  particle. Rigid objects (tasks in RIGID_TASKS: the pushed box) translate as a whole by the mean
  displacement of the hand particles in contact; deformable ones (plasticine) move particle by
  particle: an object particle within ``contact_distance`` of the hand's next position takes the
  displacement of its nearest hand particle, the others stay. Over a rollout it is applied step by
  step under the recorded hand motion.

The contact distance is a property of the evaluation, not of a model (every model of a table is
compared with the same baselines): 1 cm by default, about the particle spacing of the generated
scenes (`crosshand evaluate --contact-distance` changes it).
"""
from __future__ import annotations

import numpy as np

from crosshand.learn.data.episodes import Episode

PREDICTORS = ("model", "nothing_moves", "constant_velocity", "follows_hand")
BASELINES = PREDICTORS[1:]
CONTACT_DISTANCE = 0.01  # m
RIGID_TASKS = frozenset({"push"})


def _nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance [Q], index [Q]) of the nearest point to each query."""
    from scipy.spatial import cKDTree

    d, i = cKDTree(np.asarray(points, dtype=np.float64)).query(np.asarray(queries, dtype=np.float64))
    return d, i


def hand_in_contact(obj: np.ndarray, hand: np.ndarray, disp: np.ndarray, contact_distance: float) -> np.ndarray:
    """[Nh] bool: hand particles whose next position is within contact_distance of the object."""
    d, _ = _nearest(obj, hand + disp)
    return d <= contact_distance


def follow_displacement(obj: np.ndarray, hand: np.ndarray, disp: np.ndarray, contact_distance: float,
                        rigid: bool) -> np.ndarray:
    """Object displacement [No, 3] of the follows-hand baseline for one step (module docstring)."""
    out = np.zeros_like(obj)
    if rigid:
        touching = hand_in_contact(obj, hand, disp, contact_distance)
        if touching.any():
            out[:] = disp[touching].mean(0)
        return out
    d, i = _nearest(hand + disp, obj)
    near = d <= contact_distance
    out[near] = disp[i[near]]
    return out


def velocity(ep: Episode, t: int) -> np.ndarray:
    """Object displacement of the last step [No, 3] at frame t (constant-velocity baseline)."""
    if t == 0:
        return np.zeros_like(ep.obj[0])
    if ep.has_correspondence:
        return ep.obj[t] - ep.obj[t - 1]
    return np.broadcast_to(ep.obj[t].mean(0) - ep.obj[t - 1].mean(0), ep.obj[t].shape).copy()


def baseline_rollout(name: str, ep: Episode, start: int, horizon: int,
                     contact_distance: float = CONTACT_DISTANCE) -> np.ndarray:
    """Predicted object frames start+1 .. start+horizon [horizon, No, 3] of baseline `name`."""
    x0 = ep.obj[start].astype(np.float64)
    k = np.arange(1, horizon + 1, dtype=np.float64)[:, None, None]
    if name == "nothing_moves":
        return np.broadcast_to(x0, (horizon,) + x0.shape).copy()
    if name == "constant_velocity":
        return x0[None] + k * velocity(ep, start).astype(np.float64)[None]
    if name == "follows_hand":
        rigid = ep.task in RIGID_TASKS
        out, x = [], x0
        for s in range(start, start + horizon):
            x = x + follow_displacement(x, ep.hand[s].astype(np.float64), ep.hand_disp[s].astype(np.float64),
                                        contact_distance, rigid)
            out.append(x)
        return np.stack(out)
    raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")


def contact_onset(ep: Episode, contact_distance: float = CONTACT_DISTANCE, first: int = 0) -> int | None:
    """First frame t >= first whose step t -> t+1 brings the hand into contact; None if it never does."""
    for t in range(first, ep.num_frames - 1):
        if hand_in_contact(ep.obj[t], ep.hand[t], ep.hand_disp[t], contact_distance).any():
            return t
    return None
