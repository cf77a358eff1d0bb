"""Episodes in memory: the part of an h5 episode file (crosshand.core.io schema) the world model needs."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crosshand.core.errors import SchemaError

MAX_COORDINATE = 100.0  # m: a table-top scene never reaches this far; beyond it the data is corrupt


@dataclass
class Episode:
    """One interaction episode.

    hand [T, Ne, 3] m, obj [T, No, 3] m, hand_disp [T-1, Ne, 3] m (the action: X^(e)_{t+1} - X^(e)_t).
    has_correspondence: object particle i is the same material point in every frame (simulation);
    False for measured clouds, whose points are resampled independently per frame.
    """

    hand: np.ndarray
    obj: np.ndarray
    hand_disp: np.ndarray
    domain: str
    embodiment: str
    task: str
    has_correspondence: bool
    name: str
    dt: float = 0.0
    schema_version: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = self.hand.shape[0]
        if self.hand.ndim != 3 or self.hand.shape[2] != 3:
            raise SchemaError(f"{self.name}: hand particles must be [T, Ne, 3], got {self.hand.shape}")
        if self.obj.ndim != 3 or self.obj.shape[2] != 3 or self.obj.shape[0] != T:
            raise SchemaError(f"{self.name}: object particles must be [T={T}, No, 3], got {self.obj.shape}")
        if self.hand_disp.shape != (T - 1,) + self.hand.shape[1:]:
            raise SchemaError(f"{self.name}: hand displacement must be [T-1={T - 1}, Ne, 3], got {self.hand_disp.shape}")
        if T < 2:
            raise SchemaError(f"{self.name}: an episode needs at least 2 frames, got {T}")
        for key, arr in (("hand", self.hand), ("obj", self.obj), ("hand_disp", self.hand_disp)):
            if not np.all(np.isfinite(arr)):
                raise SchemaError(f"{self.name}: {key} contains NaN or inf")
            big = float(np.abs(arr).max()) if arr.size else 0.0
            if big > MAX_COORDINATE:
                raise SchemaError(f"{self.name}: {key} has a coordinate of {big:.3g} m (more than "
                                  f"{MAX_COORDINATE:g} m from the origin): a corrupt value, or not in metres")

    @property
    def num_frames(self) -> int:
        return self.hand.shape[0]


def expand_paths(pattern: str) -> list[str]:
    """A file, a directory (all *.h5 inside, recursively) or a glob -> sorted list of episode files
    (crosshand.core.io.list_episodes: temporary files of unfinished writes are never listed); [] if none."""
    from crosshand.core.io import list_episodes

    try:
        return [str(f) for f in list_episodes(pattern)]
    except SchemaError:
        return []


def load_episode(path: str | os.PathLike) -> Episode:
    """Read one episode file written by crosshand.core.io (or real): particles, actions and the describing attrs."""
    from crosshand.core.io import read_episode

    return episode_from_sim_io(read_episode(path), str(path))


def episode_from_sim_io(ep: Any, name: str) -> Episode:
    """Adapter from crosshand.core.io's episode object to the world model's Episode."""
    hand = np.asarray(ep.hand_particles, dtype=np.float32)
    obj = np.asarray(ep.object_particles, dtype=np.float32)
    disp = getattr(ep, "hand_displacement", None)
    disp = np.diff(hand, axis=0) if disp is None else np.asarray(disp, dtype=np.float32)
    return Episode(hand=hand, obj=obj, hand_disp=disp, domain=str(ep.domain), embodiment=str(ep.embodiment),
                   task=str(ep.task), has_correspondence=bool(ep.has_correspondence), name=name,
                   dt=float(getattr(ep, "dt", 0.0)), schema_version=str(getattr(ep, "schema_version", "")))
