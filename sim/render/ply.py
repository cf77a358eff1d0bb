"""PLY export/import of particle states with per-particle attributes (binary little-endian).

Layout: one `vertex` element with x, y, z and one property per attribute component. An
attribute [N] is one property `name`; an attribute [N, k] is k properties `name_0 ... name_{k-1}`.
PLY has no 64-bit integers and no booleans, so those are stored in the nearest PLY type (int64
values must fit in int32) and a header comment records the original dtype and shape:

    comment crosshand_attr <name> <numpy dtype> <k or 0 for a 1-D attribute>

`read_ply` uses those comments to give back exactly the arrays that were written (dtype, shape and
bits). Files from other tools (no such comments) read as one 1-D array per property; binary
big-endian is read too, ASCII PLY is not.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from crosshand.core.atomic import write_bytes_atomic
from crosshand.sim.render.colors import RenderInputError

# numpy dtype -> PLY type name (little-endian numpy code used on disk)
_TO_PLY = {"int8": "char", "uint8": "uchar", "int16": "short", "uint16": "ushort", "int32": "int",
           "uint32": "uint", "float32": "float", "float64": "double"}
_FROM_PLY = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
             "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
             "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
# dtypes PLY lacks, and what they are stored as
_STORED_AS = {"bool": "uint8", "int64": "int32", "uint64": "uint32"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class PlyError(RenderInputError):
    """A PLY file is malformed or uses a feature this reader does not support."""


def write_ply(path: str | os.PathLike, points: np.ndarray,
              attributes: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write particles [N, 3] (float32 or float64, kept as given) and attributes [N] or [N, k]."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise RenderInputError(f"write_ply {path}: points must be [N, 3], got {points.shape}")
    if points.dtype not in (np.float32, np.float64):
        points = points.astype(np.float64)
    n = len(points)
    fields = [(c, points.dtype.newbyteorder("<"), points[:, i]) for i, c in enumerate("xyz")]
    comments = []
    for name, value in (attributes or {}).items():
        if not _NAME.match(name) or name in ("x", "y", "z"):
            raise RenderInputError(f"write_ply {path}: attribute name {name!r} must be an identifier other than x/y/z")
        arr = np.asarray(value)
        if arr.ndim not in (1, 2) or arr.shape[0] != n:
            raise RenderInputError(f"write_ply {path}: attribute {name!r} has shape {arr.shape}, expected [{n}] or [{n}, k]")
        dt = arr.dtype.name
        stored = _STORED_AS.get(dt, dt)
        if stored not in _TO_PLY:
            raise RenderInputError(f"write_ply {path}: attribute {name!r} has dtype {dt}, which PLY cannot hold")
        if dt in ("int64", "uint64"):
            info = np.iinfo(stored)
            if arr.size and (arr.min() < info.min or arr.max() > info.max):
                raise RenderInputError(f"write_ply {path}: attribute {name!r} ({dt}) has values outside {stored}")
        comments.append(f"comment crosshand_attr {name} {dt} {arr.shape[1] if arr.ndim == 2 else 0}")
        cols = [arr] if arr.ndim == 1 else [arr[:, j] for j in range(arr.shape[1])]
        names = [name] if arr.ndim == 1 else [f"{name}_{j}" for j in range(arr.shape[1])]
        for nm, col in zip(names, cols):
            fields.append((nm, np.dtype(stored).newbyteorder("<"), col.astype(stored)))
    seen = set()
    for nm, _, _ in fields:
        if nm in seen:
            raise RenderInputError(f"write_ply {path}: property {nm!r} appears twice (attribute names clash)")
        seen.add(nm)

    record = np.empty(n, dtype=[(nm, dt) for nm, dt, _ in fields])
    for nm, _, col in fields:
        record[nm] = col
    header = ["ply", "format binary_little_endian 1.0", "comment written by crosshand crosshand.sim.render.ply", *comments,
              f"element vertex {n}"]
    header += [f"property {_TO_PLY[np.dtype(dt).name]} {nm}" for nm, dt, _ in fields]
    header.append("end_header")
    return write_bytes_atomic(path, ("\n".join(header) + "\n").encode("ascii") + record.tobytes())


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a binary PLY vertex element -> (points [N, 3], {attribute: array})."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PlyError(f"PLY file not found: {path}") from None
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise PlyError(f"{path}: not a PLY file (no 'ply' magic or no end_header)")
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = data[end + len(b"end_header\n"):]

    fmt, meta, props, n, element = None, {}, [], None, None
    for line in header[1:]:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "comment" and len(tok) == 5 and tok[1] == "crosshand_attr":
            meta[tok[2]] = (tok[3], int(tok[4]))
        elif tok[0] == "element":
            if element is not None:
                raise PlyError(f"{path}: only a single 'vertex' element is supported, found also {tok[1]!r}")
            element, n = tok[1], int(tok[2])
        elif tok[0] == "property":
            if tok[1] == "list":
                raise PlyError(f"{path}: list properties (faces) are not supported")
            if tok[1] not in _FROM_PLY:
                raise PlyError(f"{path}: unknown property type {tok[1]!r}")
            props.append((tok[2], tok[1]))
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise PlyError(f"{path}: format {fmt!r} not supported (binary little/big-endian only)")
    if element != "vertex" or n is None:
        raise PlyError(f"{path}: no vertex element")
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(nm, order + _FROM_PLY[t]) for nm, t in props])
    if len(body) < n * dtype.itemsize:
        raise PlyError(f"{path}: truncated: {n} vertices need {n * dtype.itemsize} bytes, file has {len(body)}")
    rec = np.frombuffer(body, dtype=dtype, count=n)
    names = [nm for nm, _ in props]
    for c in "xyz":
        if c not in names:
            raise PlyError(f"{path}: vertex element has no {c!r} property")
    points = np.stack([rec[c] for c in "xyz"], axis=1).astype(rec.dtype["x"].newbyteorder("="))

    attrs: dict[str, np.ndarray] = {}
    used = set("xyz")
    for name, (dt, k) in meta.items():
        cols = [name] if k == 0 else [f"{name}_{j}" for j in range(k)]
        missing = [c for c in cols if c not in names]
        if missing:
            raise PlyError(f"{path}: attribute {name!r} is missing properties {missing}")
        arr = np.stack([rec[c] for c in cols], axis=1) if k else rec[name]
        attrs[name] = arr.astype(dt)
        used.update(cols)
    for nm in names:
        if nm not in used:
            attrs[nm] = rec[nm].astype(rec.dtype[nm].newbyteorder("="))
    return points, attrs
