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
* ``pushed_out`` (rigid objects only; "n/a" for deformable and flat ones): the box is a rigid body the hand
  may not enter, moved only by the part of each hand particle's step that goes into a shell of
  thickness ``contact_distance`` around the convex hull of its particles, along that face's normal
  (the push-out rule of learn/model/physics_prior.py, the push preset's base, called from here so
  the baseline and the base are one rule). Unlike ``follows_hand`` it does not drag the box with a
  hand sliding along it or passing near it, and a hand particle sitting inside the shell pushes by
  the closing of its gap, so its one-step error hardly depends on how many hand particles are kept;
  on the push data it is the strongest rule of the four on the 10-step columns (docs/results.md,
  tenth round). A model whose base is this rule must beat it to show its network adds anything.

The contact distance is a property of the evaluation, not of a model (every model of a table is
compared with the same baselines): 1 cm by default, about the particle spacing of the generated
scenes (`crosshand evaluate --contact-distance` changes it).
"""
from __future__ import annotations

import numpy as np

from crosshand.learn.data.episodes import Episode

PREDICTORS = ("model", "nothing_moves", "constant_velocity", "follows_hand", "pushed_out")
BASELINES = PREDICTORS[1:]
CONTACT_DISTANCE = 0.01  # m
RIGID_TASKS = frozenset({"push"})
RIGID_ONLY = frozenset({"pushed_out"})  # baselines of a rigid object: not applicable to deformable ones


def applies(name: str, ep: Episode) -> bool:
    """Whether baseline `name` predicts episode ep: pushed_out needs a rigid object with a solid hull
    (its first frame's particles not all on one plane; a flat one has no inside to push out of)."""
    if name not in RIGID_ONLY:
        return True
    x = np.asarray(ep.obj[0], dtype=np.float64)
    return ep.task in RIGID_TASKS and len(x) >= 4 and np.linalg.matrix_rank(x - x.mean(0), tol=1e-6) == 3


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


def pushed_out_displacement(obj: np.ndarray, hand: np.ndarray, disp: np.ndarray, shell: float) -> np.ndarray:
    """Object displacement [No, 3] of the pushed-out baseline for one step (module docstring), in float64."""
    import torch

    from crosshand.learn.model.physics_prior import push_out_displacement

    def t(a):
        return torch.from_numpy(np.asarray(a, dtype=np.float64))

    one = torch.zeros(len(obj), dtype=torch.long), torch.zeros(len(hand), dtype=torch.long)
    return push_out_displacement(t(obj), one[0], t(hand), t(disp), one[1], 1, shell).numpy()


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
    if name in ("follows_hand", "pushed_out"):
        if not applies(name, ep):
            raise ValueError(f"the {name} baseline moves a rigid object; {ep.name} is a {ep.task!r} episode")
        rigid = ep.task in RIGID_TASKS
        out, x = [], x0
        for s in range(start, start + horizon):
            h, u = ep.hand[s].astype(np.float64), ep.hand_disp[s].astype(np.float64)
            x = x + (follow_displacement(x, h, u, contact_distance, rigid) if name == "follows_hand"
                     else pushed_out_displacement(x, h, u, contact_distance))
            out.append(x)
        return np.stack(out)
    raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")


def contact_onset(ep: Episode, contact_distance: float = CONTACT_DISTANCE, first: int = 0) -> int | None:
    """First frame t >= first whose step t -> t+1 brings the hand into contact; None if it never does."""
    for t in range(first, ep.num_frames - 1):
        if hand_in_contact(ep.obj[t], ep.hand[t], ep.hand_disp[t], contact_distance).any():
            return t
    return None
