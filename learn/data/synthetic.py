"""Toy kinematic pushing episodes for tests, benchmarks and smoke runs (not physics).

A box of jittered grid particles rests on the table; a "hand" (a rigid set of particles whose shape
is the embodiment) moves towards it in the x-y plane. Quasi-static pushing without rotation: after
each hand step, the box translates along the hand's motion direction u by the smallest s >= 0 that
takes every hand particle out of the box grown by a contact margin (slab test of the ray p - s u
against the box). The object therefore moves rigidly only where the hand's next position
penetrates it: a local, learnable rule that still needs information to travel across the box.

"real" episodes add Gaussian observation noise and reorder the object particles every frame
(no correspondences), as a measured point cloud would be.
"""
from __future__ import annotations

from dataclasses import dataclass

import zlib

import numpy as np

from crosshand.learn.data.episodes import Episode

CONTACT_MARGIN = 0.004  # m


def hand_shape(embodiment: str, rng: np.random.Generator) -> np.ndarray:
    """Particle offsets [Ne, 3] of a toy hand, relative to its centre (m)."""
    if embodiment == "ball":
        pts = rng.normal(size=(24, 3))
        return 0.008 * pts / np.linalg.norm(pts, axis=1, keepdims=True)
    if embodiment == "bar":
        y = np.linspace(-0.02, 0.02, 11)
        return np.stack([np.zeros_like(y), y, np.zeros_like(y)], 1) + rng.normal(scale=5e-4, size=(11, 3))
    if embodiment == "fork":
        pts = rng.normal(size=(24, 3))
        pts = 0.005 * pts / np.linalg.norm(pts, axis=1, keepdims=True)
        pts[:12, 1] += 0.012
        pts[12:, 1] -= 0.012
        return pts
    if embodiment == "pad":
        g = np.stack(np.meshgrid([0.0], np.linspace(-0.012, 0.012, 4), np.linspace(-0.006, 0.006, 3), indexing="ij"), -1)
        return g.reshape(-1, 3) + rng.normal(scale=5e-4, size=(12, 3))
    raise ValueError(f"unknown toy embodiment {embodiment!r}; known: ball, bar, fork, pad")


TOY_EMBODIMENTS = ("ball", "bar", "fork", "pad")


def _exit_distance(p: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For points p [N, 2] inside the box [lo, hi] (x-y), the distance along -u to leave it [N]."""
    s = np.full(p.shape[0], np.inf)
    for a in range(2):
        if abs(u[a]) > 1e-12:
            # moving the box by +s u moves p by -s u relative to it; exit through the far slab
            bound = lo[a] if u[a] > 0 else hi[a]
            s = np.minimum(s, (p[:, a] - bound) / u[a])
    return np.maximum(s, 0.0)


@dataclass
class PushingSpec:
    frames: int = 12
    box_n: tuple[int, int, int] = (4, 4, 2)
    spacing: float = 0.01    # m between box particles
    jitter: float = 5e-4     # m
    speed: tuple[float, float] = (0.002, 0.004)  # m per frame
    noise: float = 5e-4      # m, observation noise of "real" episodes


def pushing_episode(rng: np.random.Generator, embodiment: str = "ball", domain: str = "sim",
                    spec: PushingSpec = PushingSpec(), name: str = "episode") -> Episode:
    nx, ny, nz = spec.box_n
    g = np.stack(np.meshgrid(*(np.arange(n) * spec.spacing for n in (nx, ny, nz)), indexing="ij"), -1).reshape(-1, 3)
    g = g - g.mean(0) + np.array([0.0, 0.0, 0.5 * spec.spacing * nz])
    box = g + rng.normal(scale=spec.jitter, size=g.shape)
    half = 0.5 * spec.spacing * np.array([nx, ny])
    shape = hand_shape(embodiment, np.random.default_rng(zlib.crc32(embodiment.encode())))
    # start 1.5-3.5 cm outside the box, heading at the box centre with some spread
    phi = rng.uniform(0, 2 * np.pi)
    dist = float(np.max(half)) + rng.uniform(0.015, 0.035)
    centre = np.array([dist * np.cos(phi), dist * np.sin(phi), 0.5 * spec.spacing * nz])
    heading = phi + np.pi + rng.uniform(-0.35, 0.35)
    speed = rng.uniform(*spec.speed)
    offset = np.zeros(3)  # box translation so far
    hands, objs, centres, touching = [centre + shape], [box.copy()], [centre.copy()], [False]
    for _ in range(spec.frames - 1):
        heading += rng.normal(scale=0.08)
        u = np.array([np.cos(heading), np.sin(heading)])
        centre = centre + np.array([u[0], u[1], 0.0]) * speed
        hp = (centre + shape)[:, :2] - offset[:2]  # hand particles in the box's frame
        lo, hi = -half - CONTACT_MARGIN, half + CONTACT_MARGIN
        inside = np.all((hp > lo) & (hp < hi), axis=1)
        if inside.any():
            s = float(_exit_distance(hp[inside], u, lo, hi).max())
            offset[:2] += s * u
        hands.append(centre + shape)
        objs.append(box + offset)
        centres.append(centre.copy())
        touching.append(bool(inside.any()))
    hand = np.asarray(hands, dtype=np.float32)
    obj = np.asarray(objs, dtype=np.float32)
    corr = domain == "sim"
    if not corr:
        obj = obj + rng.normal(scale=spec.noise, size=obj.shape).astype(np.float32)
        obj = np.stack([o[rng.permutation(len(o))] for o in obj])
    return Episode(hand=hand, obj=obj, hand_disp=np.diff(hand, axis=0), domain=domain, embodiment=embodiment,
                   task="push", has_correspondence=corr, name=name, dt=0.05,
                   attrs={"wrist_xyz": np.asarray(centres, dtype=np.float32), "contact": np.asarray(touching)})


def pushing_episodes(n: int, seed: int = 0, embodiment: str = "ball", domain: str = "sim",
                     spec: PushingSpec = PushingSpec()) -> list[Episode]:
    rng = np.random.default_rng(seed)
    return [pushing_episode(rng, embodiment, domain, spec, name=f"{domain}_{embodiment}_{seed}_{i:04d}.h5")
            for i in range(n)]


def to_sim_io(ep: Episode, seed: int = -1):
    """The toy episode as a schema-valid crosshand.core.io Episode: the hand is one rigid link whose "joints"
    are the wrist's x, y, z (so qpos = wrist position, identity orientation)."""
    from crosshand.core.io import Episode as IoEpisode, EpisodeMeta

    xyz = ep.attrs["wrist_xyz"]  # [T, 3]
    T = xyz.shape[0]
    pose = np.concatenate([xyz, np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))], 1).astype(np.float32)
    meta = EpisodeMeta(dt=ep.dt, domain=ep.domain, embodiment=ep.embodiment, task=ep.task, link_names=["palm"],
                       joint_names=["x", "y", "z"], seed=seed, config="generator: crosshand.learn.data.synthetic.pushing_episode\n",
                       params={"contact_margin_m": CONTACT_MARGIN}, has_correspondence=ep.has_correspondence)
    return IoEpisode(meta=meta, hand_particles=ep.hand, hand_link_ids=np.zeros(ep.hand.shape[1], dtype=np.int32),
                     hand_qpos=xyz.astype(np.float32), wrist_pose=pose, object_particles=ep.obj,
                     action_qpos=xyz[1:].astype(np.float32), action_wrist=pose[1:], contact=ep.attrs["contact"][:, None],
                     hand_displacement=ep.hand_disp.astype(np.float32))


def write_pushing_dataset(root, n: int, embodiment: str = "ball", domain: str = "sim", seed: int = 0,
                          spec: PushingSpec = PushingSpec(), start_index: int = 0) -> list:
    """Write n toy pushing episodes with crosshand.core.io under root/<embodiment>/push/ (use separate roots for
    sim and real); returns the paths."""
    from crosshand.core.io import episode_path, write_episode

    rng = np.random.default_rng([seed, zlib.crc32(f"{embodiment}/{domain}".encode())])
    paths = []
    for i in range(start_index, start_index + n):
        ep = pushing_episode(rng, embodiment, domain, spec)
        paths.append(write_episode(episode_path(root, embodiment, "push", i),
                                   to_sim_io(ep, seed=seed)))
    return paths


def main(argv: list[str] | None = None) -> int:
    """python -m crosshand.learn.data.synthetic --out DIR [--episodes N] [--embodiments ball bar] [--real N]"""
    import argparse

    p = argparse.ArgumentParser(description="write toy pushing episodes (crosshand.core.io schema) for smoke runs")
    p.add_argument("--out", required=True)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--embodiments", nargs="+", default=["ball"])
    p.add_argument("--real", type=int, default=0, help="also write this many measured-style episodes per hand")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    from pathlib import Path

    for emb in a.embodiments:
        write_pushing_dataset(Path(a.out) / "sim", a.episodes, emb, "sim", a.seed)
        if a.real:
            write_pushing_dataset(Path(a.out) / "real", a.real, emb, "real", a.seed)
    print(f"wrote toy pushing episodes under {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
