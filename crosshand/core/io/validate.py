"""Checks of the episode schema: structure (attributes, datasets, dtypes, shapes) and values.

Every check collects all the problems it finds and raises one `SchemaError` naming the file and
each problem, so a broken file is diagnosed in one go. The writer runs the same value checks
before writing, the reader on every window it reads, `validate_episode` on the whole file.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from crosshand.core.errors import SchemaError
from crosshand.core.io.schema import (DATASETS, DOMAINS, EXTRA_GROUP, FRAME, QPOS_ACTION_KINDS, ROOT_ATTRS, SCHEMA_NAME,
                           SCHEMA_VERSION, UNITS, WRIST_ACTION_KINDS)

QUAT_NORM_TOL = 1e-3  # |norm - 1| allowed for stored float32 unit quaternions
DISPLACEMENT_TOL = 1e-5  # m; action/hand_displacement vs the difference of hand/particles


@dataclass(frozen=True)
class EpisodeInfo:
    """Sizes and identity of a structurally valid episode file."""
    path: str
    n_frames: int  # T
    n_hand: int  # Ne
    n_object: int  # No
    n_dof: int
    n_links: int
    n_wrist: int  # 7 (pose action) or 6 (delta action)
    domain: str
    embodiment: str
    task: str
    extras: dict[str, bool]  # extra dataset name -> per_frame


def fail(path: str | os.PathLike, problems: list[str]) -> None:
    if problems:
        raise SchemaError(f"{os.fspath(path)}: " + "; ".join(problems))


def bind_dims(shapes: Mapping[str, tuple[int, ...]]) -> tuple[dict[str, int], list[str]]:
    """Dataset shapes -> (symbol sizes, problems): checks ranks, fixed sizes and that each symbol
    (T, Ne, ...; "T-1" counts as T) has one size across all datasets."""
    dims: dict[str, int] = {}
    source: dict[str, str] = {}
    problems: list[str] = []
    for spec in DATASETS:
        if spec.path not in shapes:
            continue
        shape = tuple(shapes[spec.path])
        if len(shape) != len(spec.dims):
            problems.append(f"dataset {spec.path} has shape {shape}, expected rank {len(spec.dims)} "
                            f"[{', '.join(map(str, spec.dims))}]")
            continue
        for axis, (sym, n) in enumerate(zip(spec.dims, shape)):
            if isinstance(sym, int):
                if n != sym:
                    problems.append(f"dataset {spec.path} axis {axis} is {n}, expected {sym}")
                continue
            name, n_eff = ("T", n + 1) if sym == "T-1" else (sym, n)
            if name not in dims:
                dims[name], source[name] = n_eff, spec.path
            elif dims[name] != n_eff:
                want = dims[name] - 1 if sym == "T-1" else dims[name]
                problems.append(f"dataset {spec.path} axis {axis} is {n}, expected {sym}={want} "
                                f"(from {source[name]} shape {tuple(shapes[source[name]])})")
    if "T" in dims and dims["T"] < 2 and not problems:
        problems.append(f"an episode needs at least 2 frames (one transition), got T={dims['T']}")
    if "n_wrist" in dims and dims["n_wrist"] not in WRIST_ACTION_KINDS.values():
        problems.append(f"dataset action/wrist has width {dims['n_wrist']}, expected 7 (pose) or 6 (delta)")
    return dims, problems


def _is_str(x: Any) -> bool:
    return isinstance(x, str)


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _str_list(x: Any) -> list[str] | None:
    if x is None:
        return None
    arr = np.asarray(x)
    if arr.ndim != 1:
        return None
    out = [v.decode() if isinstance(v, bytes) else v for v in arr.tolist()]
    return out if all(isinstance(v, str) for v in out) else None


def check_root_attrs(attrs: Mapping[str, Any]) -> list[str]:
    """Root attribute problems. Schema name and version are checked first by the caller."""
    problems = [f"missing root attribute {name!r} ({doc})" for name, doc in ROOT_ATTRS.items() if name not in attrs]
    get = attrs.get
    if "units" in attrs and get("units") != UNITS:
        problems.append(f"attribute units is {get('units')!r}, this schema is {UNITS!r}")
    if "frame" in attrs and get("frame") != FRAME:
        problems.append(f"attribute frame is {get('frame')!r}, this schema is {FRAME!r}")
    dt = get("dt")
    if "dt" in attrs and not (isinstance(dt, (float, np.floating, int, np.integer)) and np.isfinite(dt) and dt > 0):
        problems.append(f"attribute dt must be a finite float > 0 s, got {dt!r}")
    if "domain" in attrs and get("domain") not in DOMAINS:
        problems.append(f"attribute domain is {get('domain')!r}, expected one of {list(DOMAINS)}")
    for name in ("embodiment", "task"):
        if name in attrs and not (_is_str(get(name)) and get(name)):
            problems.append(f"attribute {name} must be a non-empty string, got {get(name)!r}")
    for name in ("code_version", "config", "created"):
        if name in attrs and not _is_str(get(name)):
            problems.append(f"attribute {name} must be a string, got {type(get(name)).__name__}")
    if "seed" in attrs and not _is_int(get("seed")):
        problems.append(f"attribute seed must be an integer, got {get('seed')!r}")
    if "has_correspondence" in attrs and not isinstance(get("has_correspondence"), (bool, np.bool_)):
        problems.append(f"attribute has_correspondence must be a bool, got {get('has_correspondence')!r}")
    if "params" in attrs:
        from crosshand.core.io.labels import find_hidden

        try:
            params = json.loads(get("params"))
            if not isinstance(params, dict):
                problems.append("attribute params must be a JSON object")
            elif find_hidden(params):
                problems.append(f"attribute params carries hidden parameters {find_hidden(params)}: "
                                f"they belong in a label file")
        except (TypeError, ValueError) as e:
            problems.append(f"attribute params is not JSON text: {e}")
    return problems


FILE_NAME_LABELS = ("hand/link_ids attribute link_names", "hand/qpos attribute joint_names",
                    "action/qpos attribute kind", "action/wrist attribute kind")


def check_names(dims: Mapping[str, int], link_names: Any, joint_names: Any, qpos_kind: Any,
                wrist_kind: Any, labels: tuple[str, str, str, str] = FILE_NAME_LABELS) -> list[str]:
    """Problems with the name lists and action kinds that qualify the datasets; `labels` says
    where each of the four lives (file attributes, or EpisodeMeta fields for the writer)."""
    problems = []
    links, joints = _str_list(link_names), _str_list(joint_names)
    if links is None:
        problems.append(f"{labels[0]} must be a list of strings")
    elif "n_links" in dims and len(links) != dims["n_links"]:
        problems.append(f"contact has {dims['n_links']} link columns but {labels[0]} lists {len(links)} links")
    if joints is None:
        problems.append(f"{labels[1]} must be a list of strings")
    elif "n_dof" in dims and len(joints) != dims["n_dof"]:
        problems.append(f"hand/qpos has {dims['n_dof']} joints but {labels[1]} lists {len(joints)}")
    if qpos_kind not in QPOS_ACTION_KINDS:
        problems.append(f"{labels[2]} is {qpos_kind!r}, expected one of {list(QPOS_ACTION_KINDS)}")
    if wrist_kind not in WRIST_ACTION_KINDS:
        problems.append(f"{labels[3]} is {wrist_kind!r}, expected one of {list(WRIST_ACTION_KINDS)}")
    elif "n_wrist" in dims and dims["n_wrist"] != WRIST_ACTION_KINDS[wrist_kind]:
        problems.append(f"action/wrist has width {dims['n_wrist']} but {labels[3]} {wrist_kind!r} needs "
                        f"{WRIST_ACTION_KINDS[wrist_kind]}")
    return problems


def check_structure(f: Any, path: str | os.PathLike) -> EpisodeInfo:
    """Structural validation of an open h5py.File (no data read). Raises SchemaError."""
    import h5py

    attrs = f.attrs
    schema = attrs.get("schema")
    if schema != SCHEMA_NAME:
        fail(path, [f"not a crosshand episode file (root attribute schema = {schema!r}, expected {SCHEMA_NAME!r})"])
    version = attrs.get("schema_version")
    if not _is_int(version):
        fail(path, [f"root attribute schema_version missing or not an integer ({version!r})"])
    if int(version) != SCHEMA_VERSION:
        hint = "written by a newer crosshand: upgrade to read it" if version > SCHEMA_VERSION else \
            "an older schema with no migration"
        fail(path, [f"schema_version {int(version)} is not supported by this reader (version {SCHEMA_VERSION}; {hint})"])
    problems = check_root_attrs(attrs)

    shapes: dict[str, tuple[int, ...]] = {}
    for spec in DATASETS:
        obj = f.get(spec.path)
        if not isinstance(obj, h5py.Dataset):
            problems.append(f"missing dataset {spec.path} ({spec.doc})")
            continue
        if obj.dtype != spec.dtype:
            problems.append(f"dataset {spec.path} has dtype {obj.dtype}, expected {spec.dtype}")
        shapes[spec.path] = obj.shape
    dims, shape_problems = bind_dims(shapes)
    problems += shape_problems

    def ds_attr(p: str, name: str) -> Any:
        obj = f.get(p)
        return obj.attrs.get(name) if isinstance(obj, h5py.Dataset) else None

    problems += check_names(dims, ds_attr("hand/link_ids", "link_names"), ds_attr("hand/qpos", "joint_names"),
                            ds_attr("action/qpos", "kind"), ds_attr("action/wrist", "kind"))

    extras: dict[str, bool] = {}
    group = f.get(EXTRA_GROUP)
    if group is not None:
        for name, obj in group.items():
            if not isinstance(obj, h5py.Dataset):
                problems.append(f"{EXTRA_GROUP}/{name} is not a dataset")
                continue
            per_frame = obj.attrs.get("per_frame")
            if not isinstance(per_frame, (bool, np.bool_)):
                problems.append(f"dataset {EXTRA_GROUP}/{name} needs a bool attribute per_frame")
                continue
            if per_frame and (obj.ndim == 0 or ("T" in dims and obj.shape[0] != dims["T"])):
                problems.append(f"dataset {EXTRA_GROUP}/{name} is per-frame but has shape {obj.shape}, "
                                f"expected [T={dims.get('T')}, ...]")
            extras[name] = bool(per_frame)
    fail(path, problems)
    return EpisodeInfo(os.fspath(path), dims["T"], dims["Ne"], dims["No"], dims["n_dof"], dims["n_links"],
                       dims["n_wrist"], str(attrs["domain"]), str(attrs["embodiment"]), str(attrs["task"]), extras)


def _first_bad(mask_per_frame: np.ndarray) -> int:
    return int(np.flatnonzero(mask_per_frame)[0])


def check_values(arrays: Mapping[str, np.ndarray], n_links: int, wrist_kind: str, frame_offset: int = 0,
                 extras: Mapping[str, np.ndarray] | None = None) -> list[str]:
    """Value problems in episode arrays keyed by Episode field name (a window starting at
    frame_offset): NaN/inf (naming the dataset and the first bad frame), link ids out of range,
    non-unit quaternions, hand displacement inconsistent with the hand particles."""
    problems = []
    for spec in DATASETS:
        arr = arrays.get(spec.field)
        if arr is None or arr.dtype.kind != "f":
            continue
        finite = np.isfinite(arr)
        if not finite.all():
            what = "transition" if spec.axis0 == "transition" else "frame"
            bad_rows = ~finite.reshape(len(arr), -1).all(axis=1)
            problems.append(f"dataset {spec.path} has {int((~finite).sum())} NaN/inf values, first at "
                            f"{what} {frame_offset + _first_bad(bad_rows)}")
    for name, arr in (extras or {}).items():
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            problems.append(f"dataset {EXTRA_GROUP}/{name} has {int((~np.isfinite(arr)).sum())} NaN/inf values")
    if problems:  # the checks below would only repeat the NaN
        return problems

    ids = arrays.get("hand_link_ids")
    if ids is not None and ids.size and (ids.min() < 0 or ids.max() >= n_links):
        problems.append(f"dataset hand/link_ids has values in [{ids.min()}, {ids.max()}], "
                        f"outside [0, {n_links}) of link_names")
    quats = [("hand/wrist_pose", arrays.get("wrist_pose"), "frame")]
    if wrist_kind == "pose":
        quats.append(("action/wrist", arrays.get("action_wrist"), "transition"))
    for path, arr, what in quats:
        if arr is None or len(arr) == 0 or arr.shape[-1] != 7:
            continue
        norm = np.linalg.norm(arr[:, 3:].astype(np.float64), axis=1)
        bad = np.abs(norm - 1.0) > QUAT_NORM_TOL
        if bad.any():
            i = _first_bad(bad)
            problems.append(f"dataset {path} quaternion (columns 3:7, wxyz) is not unit at {what} "
                            f"{frame_offset + i} (norm {norm[i]:.4g})")
    hp, disp = arrays.get("hand_particles"), arrays.get("hand_displacement")
    if hp is not None and disp is not None and len(hp) >= 2 and disp.shape == (len(hp) - 1,) + hp.shape[1:]:
        err = np.abs(disp - (hp[1:] - hp[:-1])).reshape(len(disp), -1).max(axis=1, initial=0.0)
        if (err > DISPLACEMENT_TOL).any():
            i = _first_bad(err > DISPLACEMENT_TOL)
            problems.append(f"dataset action/hand_displacement differs from hand/particles[t+1] - "
                            f"hand/particles[t] by {err[i]:.3g} m at transition {frame_offset + i}")
    return problems
