"""Reading episode files: a lazy `EpisodeFile` for training windows, `read_episode` for whole files,
and `validate_episode` for a full check. Every failure is a SchemaError naming the file."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.core.errors import SchemaError
from crosshand.core.io.episode import Episode, EpisodeMeta, frame_window
from crosshand.core.io.schema import DATASETS, EXTRA_GROUP
from crosshand.core.io.validate import EpisodeInfo, _str_list, check_structure, check_values, fail

VALIDATE_BLOCK_FRAMES = 64  # validate_episode reads this many frames at a time (bounded memory)


def _open(path: Path):
    import h5py

    if not path.is_file():
        raise SchemaError(f"{path}: episode file not found")
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise SchemaError(f"{path}: cannot open as HDF5 (truncated, still being written, or not an HDF5 "
                          f"file): {e}") from None


class EpisodeFile:
    """An open episode file: structure checked on open, data read on demand by frame window.

        with EpisodeFile(path) as f:
            f.info.n_frames, f.meta.embodiment
            win = f.read(slice(t, t + 2))     # an Episode of 2 frames and 1 transition

    Keep one open per process (h5py handles must not cross a fork): open it in each data-loader
    worker, not before forking.
    """

    def __init__(self, path: str | os.PathLike, check_data: bool = True) -> None:
        self.path = Path(path)
        self.check_data = check_data
        self._f = _open(self.path)
        try:
            self.info: EpisodeInfo = check_structure(self._f, self.path)
            self.meta: EpisodeMeta = self._read_meta()
            # h5py object lookup costs ~0.4 ms per call: resolve every dataset once, and read the
            # small static ones once, so a training window is a handful of hyperslab reads.
            self._axis0 = {spec.path: spec.axis0 for spec in DATASETS}
            self._axis0.update({f"{EXTRA_GROUP}/{k}": "frame" if pf else "static" for k, pf in self.info.extras.items()})
            self._ds = {name: self._f[name] for name in self._axis0}
            self._static: dict[str, np.ndarray] = {}
        except BaseException:
            self._f.close()
            raise

    def __enter__(self) -> "EpisodeFile":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._f.close()

    @property
    def n_frames(self) -> int:
        return self.info.n_frames

    def _read_meta(self) -> EpisodeMeta:
        a, f = self._f.attrs, self._f
        return EpisodeMeta(
            dt=float(a["dt"]), domain=str(a["domain"]), embodiment=str(a["embodiment"]), task=str(a["task"]),
            link_names=_str_list(f["hand/link_ids"].attrs["link_names"]),
            joint_names=_str_list(f["hand/qpos"].attrs["joint_names"]),
            seed=int(a["seed"]), config=str(a["config"]), params=json.loads(a["params"]),
            has_correspondence=bool(a["has_correspondence"]), qpos_action=str(f["action/qpos"].attrs["kind"]),
            wrist_action=str(f["action/wrist"].attrs["kind"]), code_version=str(a["code_version"]),
            created=str(a["created"]), schema_version=int(a["schema_version"]))

    def _slice(self, ds: Any, sel: slice | tuple) -> np.ndarray:
        try:
            return ds[sel]
        except (OSError, RuntimeError, KeyError) as e:  # a chunk beyond a truncated end, a bad filter
            raise SchemaError(f"{self.path}: cannot read dataset {ds.name} (truncated or corrupt): {e}") from None

    def dataset(self, name: str, frames: slice | int | None = None) -> np.ndarray:
        """One dataset (schema path such as 'object/particles', or 'extra/<name>'), optionally a window
        of frames (transitions a..b-2 for action datasets)."""
        ds = self._ds.get(name)
        if ds is None:
            raise SchemaError(f"{self.path}: no dataset {name!r}; it has {sorted(self._ds)}")
        axis0 = self._axis0[name]
        if axis0 == "static":
            if name not in self._static:
                self._static[name] = self._slice(ds, ())
            return self._static[name].copy()
        if frames is None:
            return self._slice(ds, ())
        a, b = frame_window(frames, self.n_frames)
        return self._slice(ds, slice(a, b) if axis0 == "frame" else slice(a, max(a, b - 1)))

    def read(self, frames: slice | int | None = None) -> Episode:
        """An Episode of the frames [a, b) (all by default) and the b-a-1 transitions between them;
        value checks (NaN/inf, link ids, quaternions, displacement) run on what was read."""
        a, b = frame_window(frames, self.n_frames)
        window = slice(a, b)
        arrays = {spec.field: self.dataset(spec.path, window) for spec in DATASETS}
        extra = {k: self.dataset(f"{EXTRA_GROUP}/{k}", window) for k, pf in self.info.extras.items() if pf}
        static = {k: self.dataset(f"{EXTRA_GROUP}/{k}") for k, pf in self.info.extras.items() if not pf}
        if self.check_data:
            fail(self.path, check_values(arrays, self.info.n_links, self.meta.wrist_action, frame_offset=a,
                                         extras={**extra, **static}))
        return Episode(meta=self.meta, **arrays, extra=extra, extra_static=static)


def read_episode(path: str | os.PathLike, frames: slice | int | None = None) -> Episode:
    """Read a whole episode (or a window of frames) with structure and value checks."""
    with EpisodeFile(path) as f:
        return f.read(frames)


def validate_episode(path: str | os.PathLike) -> EpisodeInfo:
    """Check everything: version, attributes, datasets, dtypes, shapes, and every value (read in
    blocks of frames). Returns the file's sizes; raises SchemaError naming each problem."""
    with EpisodeFile(path) as f:
        T = f.n_frames
        for a in range(0, T - 1, VALIDATE_BLOCK_FRAMES):
            f.read(slice(a, min(a + VALIDATE_BLOCK_FRAMES + 1, T)))  # overlap one frame: every transition
        return f.info
