"""One typed config tree per command, one parser.

Configs are dataclasses (draccus decodes them, so nested dataclasses and ChoiceRegistry choices
such as materials and effects work). A command's config comes from, in order:

    dataclass defaults  <-  YAML preset (--config file.yaml)  <-  dotted overrides (a.b.c=value)

Unknown keys anywhere are errors naming the full dotted key. The fully resolved config is saved
next to every artifact (`save_config`) so a run can be reproduced from its outputs alone.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Sequence, TypeVar

import yaml

from crosshand.core.errors import ConfigError, CrosshandError

C = TypeVar("C")

_OVERRIDE = re.compile(r"^--?([A-Za-z_][\w.\-]*)=(.*)$|^([A-Za-z_][\w.\-]*)=(.*)$")


def parse_overrides(overrides: Sequence[str]) -> dict[str, Any]:
    """['a.b=3', '--c=x'] -> {'a': {'b': 3}, 'c': 'x'}; values are parsed as YAML scalars/lists."""
    tree: dict[str, Any] = {}
    for item in overrides:
        m = _OVERRIDE.match(item)
        if not m:
            raise ConfigError(f"override {item!r} is not of the form key.sub=value")
        key = m.group(1) or m.group(3)
        raw = m.group(2) if m.group(1) else m.group(4)
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as e:
            raise ConfigError(f"override {key}: cannot parse value {raw!r}: {e}") from None
        node = tree
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {key}: {p!r} is set both as a value and as a section")
        node[parts[-1]] = value
    return tree


def deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping, got {type(data).__name__}")
    return data


def decode_config(cls: type[C], data: dict[str, Any], source: str = "config") -> C:
    """Decode a nested dict into the dataclass `cls`; unknown keys or bad types -> ConfigError."""
    import draccus
    from draccus.utils import DecodingError, ParsingError

    try:
        cfg = draccus.decode(cls, data)
    except (DecodingError, ParsingError) as e:
        # a config class's own validation error (raised inside draccus) is the clearer message
        # (an unknown `type:` is the registry's RegistryError, which lists the known keys)
        cause = e.__cause__ or e.__context__
        if isinstance(cause, CrosshandError):
            where = ".".join(str(k) for k in getattr(e, "key_path", ()) or ())
            raise ConfigError(f"{source}: {where + ': ' if where else ''}{cause}") from None
        raise ConfigError(f"{source}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{source}: {e}") from None
    validate = getattr(cfg, "validate", None)
    if callable(validate):
        validate()
    return cfg


def load_config(cls: type[C], config_path: str | os.PathLike | None = None,
                overrides: Sequence[str] = ()) -> C:
    data: dict[str, Any] = read_yaml(config_path) if config_path else {}
    data = deep_merge(data, parse_overrides(overrides))
    source = str(config_path) if config_path else "defaults"
    if overrides:
        source += " + overrides"
    return decode_config(cls, data, source)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    import draccus

    return draccus.encode(cfg)


def config_to_yaml(cfg: Any) -> str:
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False)


def save_config(cfg: Any, path: str | os.PathLike) -> Path:
    """Write the resolved config atomically (temp file, then rename)."""
    from crosshand.core.atomic import write_bytes_atomic

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes_atomic(p, config_to_yaml(cfg).encode())
