"""What the CLI verbs share: load a model and measured files, run compare / localise / attribute,
write their outputs (JSON, atomically)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crosshand.core.errors import ConfigError


def load(model_path: str, data: Sequence[str]):
    """(model, measurements) from a model YAML and h5 files / folders / globs."""
    from crosshand.core.io import list_episodes
    from crosshand.diagnose.measured import read_measurement
    from crosshand.diagnose.model import load_model

    p = Path(model_path)
    if p.suffix in (".pt", ".pth", ".ckpt"):
        raise ConfigError(f"{p}: --model takes a simulator model YAML (configs/diagnose/*.yaml); a world-model "
                          f"checkpoint goes to `crosshand diagnose threeway --world-model`")
    model = load_model(p)
    files: list[Path] = []
    for d in data:
        files += list_episodes(d) if not Path(d).is_file() else [Path(d)]
    if not files:
        raise ConfigError(f"no episode files found in {list(data)}")
    return model, [read_measurement(f) for f in sorted(set(files))]


def jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str | Path, obj: Any) -> Path:
    from crosshand.core.atomic import write_bytes_atomic

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes_atomic(p, json.dumps(jsonable(obj), indent=1).encode())


def read_attribution(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"attribution file not found: {p}")
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"{p}: not an attribution JSON ({e})") from None
    if "final_overrides" not in data or "accepted" not in data:
        raise ConfigError(f"{p}: not an attribution JSON (no final_overrides / accepted)")
    return data
