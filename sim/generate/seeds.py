"""Episode seeds: a pure function of (config seed, hand, task, index), the same in every process,
run and batch composition (so a resumed or re-batched run makes the same episodes)."""
from __future__ import annotations

import hashlib

import numpy as np

SEED_BITS = 31  # seeds fit every library's seed argument (SAPIEN, taichi, numpy)
# independent random streams of one episode
STREAM_ACTIONS, STREAM_PRIOR, STREAM_OBSERVE, STREAM_REOBSERVE = 0, 1, 2, 3


def episode_seed(config_seed: int, hand: str, task: str, index: int) -> int:
    """blake2b of the four values -> an int in [0, 2^31). Python's hash() is salted per process."""
    key = f"crosshand.generate/{int(config_seed)}/{hand}/{task}/{int(index)}".encode()
    return int.from_bytes(hashlib.blake2b(key, digest_size=8).digest(), "little") % (1 << SEED_BITS)


def episode_rng(seed: int, stream: int) -> np.random.Generator:
    """The generator of one stream of an episode (actions, prior, observation)."""
    return np.random.default_rng([int(seed), int(stream)])
