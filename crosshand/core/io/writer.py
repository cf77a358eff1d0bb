"""write_episode: check an Episode against the schema, then write it atomically to one HDF5 file."""
from __future__ import annotations

import math
import os
import re
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from crosshand.core.errors import SchemaError
from crosshand.core.atomic import atomic_path
from crosshand.core.io.episode import Episode, EpisodeMeta
from crosshand.core.io.labels import find_hidden, to_json
from crosshand.core.io.layout import code_version
from crosshand.core.io.schema import DATASETS, DOMAINS, EXTRA_GROUP, FRAME, SCHEMA_NAME, SCHEMA_VERSION, UNITS
from crosshand.core.io.validate import bind_dims, check_names, check_structure, check_values, fail

COMPRESSIONS = (None, "gzip", "lzf")
CHUNK_BYTES = 1 << 18  # ~256 KiB per chunk: whole frames, enough of them to keep chunk overhead small


def _now_utc() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def _meta_problems(meta: EpisodeMeta) -> list[str]:
    problems = []
    if not (isinstance(meta.dt, (int, float, np.floating, np.integer)) and math.isfinite(meta.dt) and meta.dt > 0):
        problems.append(f"meta.dt must be a finite number > 0 s, got {meta.dt!r}")
    if meta.domain not in DOMAINS:
        problems.append(f"meta.domain is {meta.domain!r}, expected one of {list(DOMAINS)}")
    for name in ("embodiment", "task"):
        v = getattr(meta, name)
        if not (isinstance(v, str) and v):
            problems.append(f"meta.{name} must be a non-empty string, got {v!r}")
    if not isinstance(meta.seed, (int, np.integer)) or isinstance(meta.seed, bool):
        problems.append(f"meta.seed must be an integer, got {meta.seed!r}")
    if not isinstance(meta.config, str):
        problems.append(f"meta.config must be YAML text (str), got {type(meta.config).__name__}; "
                        f"use crosshand.core.config.config_to_yaml(cfg)")
    if not isinstance(meta.params, dict):
        problems.append(f"meta.params must be a dict, got {type(meta.params).__name__}")
    else:
        hidden = find_hidden(meta.params)
        if hidden:
            problems.append(f"meta.params marks {hidden} as hidden: hidden parameters never go into the data "
                            f"file; split them off with crosshand.core.io.split_hidden and write them with write_labels")
    if not isinstance(meta.has_correspondence, (bool, np.bool_)):
        problems.append(f"meta.has_correspondence must be a bool, got {meta.has_correspondence!r}")
    if meta.schema_version != SCHEMA_VERSION:
        problems.append(f"meta.schema_version is {meta.schema_version}, this writer writes {SCHEMA_VERSION}")
    return problems


def _cast(spec, value, problems: list[str]) -> np.ndarray | None:
    """An Episode array -> the dataset's dtype, refusing lossy casts (int overflow, non-0/1 bools)."""
    if value is None:
        problems.append(f"dataset {spec.path} (Episode.{spec.field}) is missing")
        return None
    arr = np.asarray(value)
    if arr.dtype == object or arr.dtype.kind not in "biuf":
        problems.append(f"dataset {spec.path} has dtype {arr.dtype}, expected {spec.dtype}")
        return None
    if spec.dtype.kind == "b":
        if arr.dtype.kind != "b":
            if arr.dtype.kind == "f" or (arr.size and not np.isin(arr, (0, 1)).all()):
                problems.append(f"dataset {spec.path} must be bool (or integers 0/1), got {arr.dtype}")
                return None
        return arr.astype(np.bool_)
    if spec.dtype.kind == "i":
        if arr.dtype.kind not in "biu":
            problems.append(f"dataset {spec.path} must be integer, got {arr.dtype}")
            return None
        info = np.iinfo(spec.dtype)
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            problems.append(f"dataset {spec.path} has values outside {spec.dtype}")
            return None
        return arr.astype(spec.dtype)
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        return arr  # keep it as given so check_values names the NaN/inf where it was
    with np.errstate(over="ignore"):
        out = arr.astype(spec.dtype)
    if not np.isfinite(out).all():
        problems.append(f"dataset {spec.path} overflows {spec.dtype} (values beyond 3.4e38)")
    return out


def _extras(ep: Episode, T: int, problems: list[str]) -> dict[str, tuple[np.ndarray, bool]]:
    out: dict[str, tuple[np.ndarray, bool]] = {}
    for table, per_frame in ((ep.extra, True), (ep.extra_static, False)):
        for name, value in table.items():
            if not re.fullmatch(r"[A-Za-z0-9_.\-]+", name) or name in out:
                problems.append(f"extra name {name!r} must be unique and made of letters, digits, '_', '.', '-'")
                continue
            arr = np.asarray(value)
            if arr.dtype == object or arr.dtype.kind not in "biufS":
                problems.append(f"dataset {EXTRA_GROUP}/{name} has unsupported dtype {arr.dtype}")
                continue
            if per_frame and (arr.ndim == 0 or arr.shape[0] != T):
                problems.append(f"per-frame extra {name!r} has shape {arr.shape}, expected [T={T}, ...] "
                                f"(put arrays without a frame axis in extra_static)")
                continue
            out[name] = (arr, per_frame)
    return out


def _chunks(shape: tuple[int, ...], itemsize: int, chunk_frames: int | None) -> tuple[int, ...] | None:
    if not shape or shape[0] == 0 or 0 in shape:
        return None
    per_frame = max(int(np.prod(shape[1:], dtype=np.int64)) * itemsize, 1)
    k = chunk_frames or max(1, CHUNK_BYTES // per_frame)
    return (min(k, shape[0]),) + tuple(shape[1:])


def write_episode(path: str | os.PathLike, ep: Episode, compression: str | None = None,
                  compression_level: int | None = None, chunk_frames: int | None = None) -> Path:
    """Check `ep` against the schema and write it to `path` atomically (temp file in the same
    folder, fsync, rename): the path holds either its previous content or the whole new episode.

    compression: None, "gzip" (level 0-9, default 4) or "lzf" (fast, h5py-only); compressed
    datasets are chunked by whole frames (chunk_frames per chunk, default ~256 KiB worth).
    Raises SchemaError naming each problem (NaN/inf with dataset and frame, shapes, hidden params).
    Returns the path.
    """
    import h5py

    path = Path(path)
    where = f"refusing to write {path}"
    if compression not in COMPRESSIONS:
        raise SchemaError(f"{where}: compression {compression!r}, expected one of {list(COMPRESSIONS)}")
    if chunk_frames is not None and chunk_frames < 1:
        raise SchemaError(f"{where}: chunk_frames must be >= 1, got {chunk_frames}")
    meta = ep.meta
    problems = _meta_problems(meta)
    ep = ep.with_displacement() if ep.hand_particles is not None else ep
    arrays = {spec.field: _cast(spec, getattr(ep, spec.field), problems) for spec in DATASETS}
    dims, shape_problems = bind_dims({s.path: arrays[s.field].shape for s in DATASETS if arrays[s.field] is not None})
    problems += shape_problems
    problems += check_names(dims, meta.link_names, meta.joint_names, meta.qpos_action, meta.wrist_action,
                            labels=("meta.link_names", "meta.joint_names", "meta.qpos_action", "meta.wrist_action"))
    extras = _extras(ep, dims.get("T", -1), problems)
    fail(where, problems)
    fail(where, check_values(arrays, dims["n_links"], meta.wrist_action,
                             extras={k: v for k, (v, _) in extras.items()}))
    params_json = to_json(meta.params, "meta.params")

    opts: dict = {}
    if compression == "gzip":
        opts = {"compression": "gzip", "compression_opts": 4 if compression_level is None else compression_level}
    elif compression == "lzf":
        opts = {"compression": "lzf"}
    str_dt = h5py.string_dtype()
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            a = f.attrs
            a["schema"] = SCHEMA_NAME
            a["schema_version"] = np.int64(SCHEMA_VERSION)
            a["units"] = UNITS
            a["frame"] = FRAME
            a["dt"] = np.float64(meta.dt)
            a["domain"] = meta.domain
            a["embodiment"] = meta.embodiment
            a["task"] = meta.task
            a["seed"] = np.int64(meta.seed)
            a["code_version"] = meta.code_version if meta.code_version is not None else code_version()
            a["config"] = meta.config
            a["params"] = params_json
            a["has_correspondence"] = np.bool_(meta.has_correspondence)
            a["created"] = meta.created if meta.created is not None else _now_utc()
            for spec in DATASETS:
                arr = arrays[spec.field]
                chunks = _chunks(arr.shape, arr.dtype.itemsize, chunk_frames) if opts else None
                ds = f.create_dataset(spec.path, data=arr, chunks=chunks, **(opts if chunks else {}))
                ds.attrs["doc"] = spec.doc
            f["hand/link_ids"].attrs["link_names"] = np.array(list(meta.link_names), dtype=str_dt)
            f["hand/qpos"].attrs["joint_names"] = np.array(list(meta.joint_names), dtype=str_dt)
            f["action/qpos"].attrs["kind"] = meta.qpos_action
            f["action/wrist"].attrs["kind"] = meta.wrist_action
            for name, (arr, per_frame) in extras.items():
                chunks = _chunks(arr.shape, arr.dtype.itemsize, chunk_frames) if opts and per_frame else None
                ds = f.create_dataset(f"{EXTRA_GROUP}/{name}", data=arr, chunks=chunks, **(opts if chunks else {}))
                ds.attrs["per_frame"] = np.bool_(per_frame)
        with h5py.File(tmp, "r") as f:  # what lands at `path` has passed the reader's structural check
            check_structure(f, path)
    return path
