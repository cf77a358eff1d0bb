"""Surface particles of a hand: sampled once per link, stored in link frames.

Recipe per hand (deterministic per seed):
1. Each link's geometry (collision by default, `particles.geometry: visual` for visual meshes)
   becomes triangle meshes in the link frame (crosshand.robots.geometry).
2. The total count Ne is split over links by surface area with a floor of `min_per_link`
   (largest-remainder rounding, so the counts sum to Ne exactly).
3. Per link: oversample the surface uniformly (trimesh, seeded per (seed, link name)), drop
   samples that lie inside another piece of the same link (overlapping boxes of a palm are not
   surface), then farthest point sampling (fpsample) down to the link's count. FPS spreads the
   particles evenly, so neighbour graphs over them have a regular density.
Results are cached as npz (never pickle) under cache_dir()/particles, keyed by a hash of the mesh
contents, placements, counts, seed and this module's SAMPLER_VERSION.
"""
from __future__ import annotations

import hashlib
import os
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from crosshand.core.paths import cache_dir
from crosshand.core.errors import ConfigError

from crosshand.robots.geometry import geometry_content_key, geometry_mesh, inside_piece, link_geometries

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand

SAMPLER_VERSION = 1
OVERSAMPLE = 16  # candidate surface samples per kept particle before FPS
MIN_CANDIDATES = 256


@dataclass
class HandParticles:
    points: np.ndarray  # [Ne, 3] float32, in the frame of link link_names[link_ids[i]]
    normals: np.ndarray  # [Ne, 3] float32 outward surface normals, link frame
    link_ids: np.ndarray  # [Ne] int64 index into link_names
    link_names: list[str]

    @property
    def count(self) -> int:
        return len(self.points)

    def counts_per_link(self) -> dict[str, int]:
        c = np.bincount(self.link_ids, minlength=len(self.link_names))
        return {n: int(k) for n, k in zip(self.link_names, c) if k}


def allocate_counts(areas: np.ndarray, total: int, minimum: int) -> np.ndarray:
    """Split `total` over items by area with a floor of `minimum` each; sums to total exactly."""
    k = len(areas)
    if k == 0:
        raise ConfigError("no link has geometry to sample particles from")
    if total < minimum * k:
        raise ConfigError(f"particles.count {total} is less than min_per_link {minimum} x {k} links with geometry")
    rest = total - minimum * k
    share = rest * areas / areas.sum()
    n = np.floor(share).astype(np.int64)
    remainder = rest - n.sum()
    order = np.argsort(-(share - n), kind="stable")  # largest remainders first, ties by index
    n[order[:remainder]] += 1
    return n + minimum


def _link_seed(seed: int, link: str) -> int:
    return int(np.random.SeedSequence([seed, zlib.crc32(link.encode())]).generate_state(1)[0])


def _sample_link(pieces, meshes, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    import fpsample
    import trimesh

    rng = np.random.default_rng(seed)
    areas = np.array([m.area for m in meshes])
    n_cand = max(MIN_CANDIDATES, OVERSAMPLE * n)
    per_piece = np.maximum(1, np.round(n_cand * areas / areas.sum()).astype(int))
    pts, nrm = [], []
    for i, (g, m) in enumerate(zip(pieces, meshes)):
        p, fi = trimesh.sample.sample_surface(m, int(per_piece[i]), seed=int(rng.integers(2**31)))
        keep = np.ones(len(p), dtype=bool)
        for j, (g2, m2) in enumerate(zip(pieces, meshes)):
            if j != i:
                keep &= ~inside_piece(g2, p, m2)
        pts.append(p[keep])
        nrm.append(m.face_normals[fi][keep])
    P, N = np.concatenate(pts), np.concatenate(nrm)
    if len(P) < n:  # fully overlapped pieces: fall back to unfiltered candidates
        P = np.concatenate([trimesh.sample.sample_surface(m, int(k), seed=int(rng.integers(2**31)))[0]
                            for m, k in zip(meshes, per_piece)])
        N = np.zeros_like(P)
    idx = fpsample.fps_sampling(P, n, start_idx=0) if n < len(P) else np.arange(len(P))
    return P[idx], N[idx]


def particle_cache_key(hand: "Hand") -> str:
    cfg = hand.description.particles
    h = hashlib.sha256(f"v{SAMPLER_VERSION}|{cfg.count}|{cfg.min_per_link}|{cfg.seed}|{cfg.geometry}|"
                       f"{OVERSAMPLE}|{MIN_CANDIDATES}".encode())
    for name in hand.link_names:
        h.update(name.encode())
        for g in link_geometries(hand.urdf.links[name], cfg.geometry):
            h.update(geometry_content_key(g))
    return h.hexdigest()[:24]


def sample_hand_particles(hand: "Hand", use_cache: bool = True) -> HandParticles:
    cfg = hand.description.particles
    key = particle_cache_key(hand)
    path = cache_dir() / "particles" / f"{hand.uid.replace('/', '_')}-{key}.npz"
    if use_cache and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return HandParticles(z["points"], z["normals"], z["link_ids"], [str(s) for s in z["link_names"]])
    links, pieces, meshes = [], [], []
    for name in hand.link_names:
        geoms = link_geometries(hand.urdf.links[name], cfg.geometry)
        if geoms:
            links.append(name)
            pieces.append(geoms)
            meshes.append([geometry_mesh(g) for g in geoms])
    areas = np.array([sum(m.area for m in ms) for ms in meshes])
    counts = allocate_counts(areas, cfg.count, cfg.min_per_link)
    pts, nrm, ids = [], [], []
    for name, geoms, ms, n in zip(links, pieces, meshes, counts):
        p, nr = _sample_link(geoms, ms, int(n), _link_seed(cfg.seed, name))
        pts.append(p)
        nrm.append(nr)
        ids.append(np.full(len(p), hand.link_names.index(name), dtype=np.int64))
    out = HandParticles(np.concatenate(pts).astype(np.float32), np.concatenate(nrm).astype(np.float32),
                        np.concatenate(ids), list(hand.link_names))
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
        np.savez(tmp, points=out.points, normals=out.normals, link_ids=out.link_ids,
                 link_names=np.array(out.link_names))
        os.replace(tmp, path)
    return out
