"""Write a generated hand's URDF + meshes into the cache, once per (generator, version, parameters).

Layout: `cache_dir()/hands/<generator>-v<version>-<digest>/<name>.urdf` + `meshes/*.obj` +
`params.json`, where digest = sha256 of the canonical JSON of (generator, version, parameters).
Bump a generator's version whenever its output for the same parameters changes, so stale cache
entries are never reused. The folder is written under a temporary name and renamed into place, so
parallel workers (ray) never see a half-written hand; the loser of a race discards its copy.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

from crosshand.core.paths import cache_dir
from crosshand.core.errors import AssetError
from crosshand.robots.urdf_writer import UrdfModel, write_urdf


def generated_hands_dir() -> Path:
    d = cache_dir() / "hands"
    d.mkdir(parents=True, exist_ok=True)
    return d


def cache_key(generator: str, version: int, params: dict[str, Any]) -> str:
    blob = json.dumps({"generator": generator, "version": version, "params": params},
                      sort_keys=True, separators=(",", ":"))
    return f"{generator}-v{version}-{hashlib.sha256(blob.encode()).hexdigest()[:16]}"


def export_cached(generator: str, version: int, params: dict[str, Any], urdf_name: str,
                  build: Callable[[], UrdfModel]) -> Path:
    """Absolute path of the cached URDF; `build()` runs only when the entry is missing."""
    folder = generated_hands_dir() / cache_key(generator, version, params)
    urdf = folder / f"{urdf_name}.urdf"
    if urdf.is_file():
        return urdf
    if folder.exists():                     # damaged entry (files deleted by hand): rebuild it
        shutil.rmtree(folder, ignore_errors=True)
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        write_urdf(build(), tmp / urdf.name)
        (tmp / "params.json").write_text(json.dumps(
            {"generator": generator, "version": version, "params": params}, sort_keys=True, indent=1) + "\n")
        try:
            os.rename(tmp, folder)
        except OSError:
            if not urdf.is_file():          # not a lost race: a real failure
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not urdf.is_file():
        raise AssetError(f"generated hand was not written: {urdf}")
    return urdf
