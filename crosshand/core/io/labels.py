"""Hidden parameters of measured-domain stand-ins: kept out of the data file, in a sidecar label file.

A generator marks a parameter hidden in either of two ways:

    params = {"material": {"E": 3e5, "yield_stress": Hidden(812.0)},        # one value
              "floor_friction": {"hidden": True, "mu": 0.41}}                # a whole section

`split_hidden(params)` gives (public, hidden) trees; the public one goes into the episode
(`EpisodeMeta.params`), the hidden one to `write_labels`. `write_episode` refuses any params that
still carry a `Hidden` value or a key named "hidden", so a forgotten split cannot leak a label
into the data. Label files live in a separate folder (never the episode's own), one JSON file
per episode named after the episode file's stem:

    labels/<episode stem>.json = {"schema": "crosshand.labels", "schema_version": 1,
                                  "episode": "<stem>", "labels": {...}}
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.core.errors import SchemaError
from crosshand.core.atomic import write_bytes_atomic
from crosshand.core.io.schema import LABELS_SCHEMA

LABELS_VERSION = 1


class Hidden:
    """Wraps a parameter value that must only ever reach the label file."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value

    def __repr__(self) -> str:
        return f"Hidden({self.value!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Hidden) and other.value == self.value


def find_hidden(params: Any, prefix: str = "params") -> list[str]:
    """Dotted paths of everything marked hidden in a params tree (empty list: safe to write)."""
    found: list[str] = []
    if isinstance(params, Hidden):
        return [prefix]
    if isinstance(params, dict):
        for k, v in params.items():
            path = f"{prefix}.{k}"
            if k == "hidden":
                found.append(path)
            else:
                found += find_hidden(v, path)
    elif isinstance(params, (list, tuple)):
        for i, v in enumerate(params):
            found += find_hidden(v, f"{prefix}[{i}]")
    return found


def split_hidden(params: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """params -> (public, hidden): the same tree split in two; each hidden value keeps its path.

    A dict with "hidden": True moves whole (without the flag); a "hidden": {...} section moves its
    content; a Hidden(v) moves v. Empty sections left behind are dropped from the public tree.
    """
    public: dict[str, Any] = {}
    hidden: dict[str, Any] = {}
    for k, v in params.items():
        if isinstance(v, Hidden):
            hidden[k] = v.value
        elif k == "hidden":
            if isinstance(v, dict):
                hidden.update(v)
            elif v is not True:
                raise SchemaError(f"params: key 'hidden' must be True (a flag) or a dict, got {v!r}")
        elif isinstance(v, dict) and v.get("hidden") is True:
            hidden[k] = {kk: vv for kk, vv in v.items() if kk != "hidden"}
        elif isinstance(v, dict):
            pub, hid = split_hidden(v)
            if pub or not v:
                public[k] = pub
            if hid:
                hidden[k] = hid
        else:
            public[k] = v
    if params.get("hidden") is True:  # the flag on this very node: everything is hidden
        return {}, {**hidden, **public}
    return public, hidden


def _jsonable(x: Any) -> Any:
    if isinstance(x, Hidden):
        return _jsonable(x.value)
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def to_json(x: Any, what: str) -> str:
    """JSON text of a params/labels tree (numpy scalars and arrays become numbers and lists)."""
    try:
        return json.dumps(_jsonable(x), sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise SchemaError(f"{what} is not JSON-serialisable (finite numbers, strings, lists, dicts): {e}") from None


def labels_path(labels_dir: str | os.PathLike, episode: str | os.PathLike) -> Path:
    """Where the labels of an episode (a path or a file stem) live."""
    return Path(labels_dir) / f"{Path(episode).stem}.json"


def write_labels(labels_dir: str | os.PathLike, episode: str | os.PathLike, labels: dict[str, Any]) -> Path:
    """Write an episode's hidden parameters (atomically) to labels_dir/<episode stem>.json.

    labels_dir must not be the folder holding the episode: datasets are folders of episode files,
    and labels must never travel with the data.
    """
    ep = Path(episode)
    labels_dir = Path(labels_dir)
    if ep.parent != Path(".") and labels_dir.resolve() == ep.parent.resolve():
        raise SchemaError(f"labels for {ep} must go to a folder other than the episode's own ({labels_dir})")
    if not isinstance(labels, dict):
        raise SchemaError(f"labels for {ep.stem} must be a dict, got {type(labels).__name__}")
    doc = {"schema": LABELS_SCHEMA, "schema_version": LABELS_VERSION, "episode": ep.stem, "labels": labels}
    text = to_json(doc, f"labels of {ep.stem}")
    return write_bytes_atomic(labels_path(labels_dir, ep), (text + "\n").encode())


def read_labels(labels_dir: str | os.PathLike, episode: str | os.PathLike) -> dict[str, Any]:
    """The hidden parameters of an episode; SchemaError naming the file if missing or malformed."""
    path = labels_path(labels_dir, episode)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(f"{path}: no label file for episode {Path(episode).stem}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SchemaError(f"{path}: label file is not valid JSON (truncated?): {e}") from None
    if not isinstance(doc, dict) or doc.get("schema") != LABELS_SCHEMA:
        raise SchemaError(f"{path}: not a crosshand label file (schema {doc.get('schema') if isinstance(doc, dict) else None!r})")
    if doc.get("schema_version") != LABELS_VERSION:
        raise SchemaError(f"{path}: label schema_version {doc.get('schema_version')!r}, this reader supports {LABELS_VERSION}")
    if doc.get("episode") != Path(episode).stem or not isinstance(doc.get("labels"), dict):
        raise SchemaError(f"{path}: label file is for episode {doc.get('episode')!r}, expected {Path(episode).stem!r}")
    return doc["labels"]
