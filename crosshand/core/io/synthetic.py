"""A small, schema-valid episode with made-up (not simulated) motion, for tests of the schema and
of its readers (learn, diagnose) that need episode files without running the simulator.

The hand is a rigid cloud carried by a wrist that slides along +x and turns about z; the object
cloud is pushed along +x by the distance the hand has moved into it (so it does respond to the
action). Every frame's hand particles equal the wrist pose applied to the base cloud.
"""
from __future__ import annotations

import numpy as np

from crosshand.core.io.episode import Episode, EpisodeMeta


def synthetic_episode(T: int = 6, n_hand: int = 40, n_object: int = 60, n_dof: int = 4, n_links: int = 3,
                      seed: int = 0, domain: str = "sim", embodiment: str = "toyhand", task: str = "push",
                      dt: float = 0.05) -> Episode:
    rng = np.random.default_rng(seed)
    base = rng.normal(scale=0.01, size=(n_hand, 3))  # hand cloud in the wrist frame, m
    t = np.arange(T)
    angle = 0.05 * t  # rad about z
    pos = np.stack([-0.05 + 0.01 * t, np.zeros(T), np.full(T, 0.03)], axis=1)
    quat = np.stack([np.cos(angle / 2), np.zeros(T), np.zeros(T), np.sin(angle / 2)], axis=1)  # wxyz
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((T, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    hand = np.einsum("tij,nj->tni", R, base) + pos[:, None, :]

    obj0 = rng.uniform([0.0, -0.02, 0.0], [0.04, 0.02, 0.03], size=(n_object, 3))
    push = np.clip(pos[:, 0] + 0.01 - obj0[:, 0].min(), 0.0, None)  # how far the hand front is past the object
    obj = obj0[None] + push[:, None, None] * np.array([1.0, 0.0, 0.0])
    if domain == "real":  # measured clouds: resampled every frame, no correspondence
        obj = np.stack([o[rng.permutation(n_object)] for o in obj]) + rng.normal(scale=1e-4, size=obj.shape)

    qpos = 0.1 * np.sin(np.outer(t, np.arange(1, n_dof + 1)) * 0.3)
    contact = np.zeros((T, n_links), dtype=bool)
    contact[:, 0] = push > 0
    meta = EpisodeMeta(dt=dt, domain=domain, embodiment=embodiment, task=task,
                       link_names=[f"link{i}" for i in range(n_links)], joint_names=[f"j{i}" for i in range(n_dof)],
                       seed=seed, config=f"task: {task}\nseed: {seed}\n", params={"object": {"E": 3.0e5}},
                       has_correspondence=domain == "sim", created="2000-01-01T00:00:00+00:00",
                       code_version="synthetic")
    return Episode(meta=meta, hand_particles=hand.astype(np.float32),
                   hand_link_ids=(np.arange(n_hand) % n_links).astype(np.int32), hand_qpos=qpos.astype(np.float32),
                   wrist_pose=np.concatenate([pos, quat], axis=1).astype(np.float32),
                   object_particles=obj.astype(np.float32), action_qpos=qpos[1:].astype(np.float32),
                   action_wrist=np.concatenate([pos, quat], axis=1)[1:].astype(np.float32), contact=contact)
