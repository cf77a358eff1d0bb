"""A digest of everything that defines a hand model: its description (joints, limits' source, rest
pose, PD gains, particle settings, primitives) and the bytes of its URDF and of every mesh the URDF
names.

A dataset folder records the digest of each hand it was written with, so resuming it after the
hand model changed (a new rest pose, a re-decimated mesh, a procedural generator that now builds
another hand for the same seed) is refused instead of mixing episodes of two hands under one name.
Only content counts: the same hand found under another asset root has the same digest.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path

from crosshand.robots.asset_paths import asset_path
from crosshand.robots.description import HandDescription

# mesh references in a URDF: <mesh filename="..."/>; package:// prefixes are resolved by the loader
# relative to the URDF's folder as well, so only the path after the package name is kept
_MESH_RE = re.compile(r'filename\s*=\s*"([^"]+)"')


def _urdf_file(desc: HandDescription) -> Path:
    p = Path(desc.urdf)
    return p if p.is_absolute() else asset_path(p)


def _mesh_files(urdf: Path, text: str) -> list[Path]:
    out = []
    for name in _MESH_RE.findall(text):
        rel = name.split("://", 1)[1].split("/", 1)[-1] if "://" in name else name
        p = (urdf.parent / rel) if not Path(rel).is_absolute() else Path(rel)
        out.append(p)
    return sorted(set(out))


def description_digest(desc: HandDescription) -> str:
    """sha256 (hex) of the description's fields (the URDF path excluded: where the asset root is
    does not change the hand), the URDF's bytes and the bytes of each mesh it names that exists
    (a missing mesh is the loader's error to report, with its name, not this digest's)."""
    h = hashlib.sha256()
    fields = dataclasses.asdict(desc)
    fields.pop("urdf")
    h.update(json.dumps(fields, sort_keys=True, default=repr).encode())
    urdf = _urdf_file(desc)
    text = urdf.read_bytes()
    h.update(hashlib.sha256(text).digest())
    for mesh in _mesh_files(urdf, text.decode(errors="replace")):
        if mesh.is_file():
            h.update(mesh.name.encode())
            h.update(hashlib.sha256(mesh.read_bytes()).digest())
    return h.hexdigest()


def hand_digest(uid: str) -> str:
    """The digest of the hand registered as `uid` (robot YAML, generator key[/arg] or YAML path)."""
    from crosshand.robots.registry import get_description

    return description_digest(get_description(uid))
