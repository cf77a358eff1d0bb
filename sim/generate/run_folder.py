"""A run folder belongs to one resolved config.

A re-run into a folder written by another config would mix two datasets (or two scenes' frames)
under one description. So before anything is written, the resolved config is compared with the
one the folder records: a difference is refused with a message naming the differing dotted keys;
a folder with outputs but no recorded config is refused too. Keys that change how, not what, is
produced (the backend, worker counts, the progress display) may differ, and so may the spelling of
a path: `runs/data` and its absolute form name one folder (two strings that resolve, from the
current directory, to one existing file or folder are the same value).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

from crosshand.core.errors import ConfigError


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings -> {dotted key: leaf value} (lists are leaves; an empty mapping is no key,
    as a section left out)."""
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def differing_keys(old: dict[str, Any], new: dict[str, Any], ignore: Iterable[str] = ()) -> list[str]:
    """Dotted keys whose values differ (or exist on one side only); a key under an ignored prefix
    is skipped."""
    ign = tuple(ignore)
    a, b = flatten(old), flatten(new)
    skip = lambda k: any(k == p or k.startswith(p + ".") for p in ign)  # noqa: E731
    return sorted(k for k in set(a) | set(b) if not skip(k) and not same_value(a.get(k, _MISSING), b.get(k, _MISSING)))


_MISSING = object()


def same_value(a: Any, b: Any) -> bool:
    """Equal, or two spellings of one existing path (relative to the current directory or absolute).
    Only existing paths: two strings that name nothing on disk are compared as strings, so a changed
    tag or name is never taken for a path."""
    if a == b:
        return True
    if not (isinstance(a, str) and isinstance(b, str)) or not a or not b:
        return False
    pa, pb = Path(a).expanduser(), Path(b).expanduser()
    try:
        return pa.exists() and pb.exists() and pa.resolve() == pb.resolve()
    except OSError:  # a name too long or otherwise not a path
        return False


def _show(v: Any) -> str:
    return "(absent)" if v is _MISSING else repr(v)


def refuse_other_config(recorded: Path, new: dict[str, Any], folder: Path, ignore: Iterable[str] = (),
                        hint: str = "use another output folder", show_values: bool = True) -> None:
    """ConfigError if `recorded` (a YAML config file) exists and differs from `new` outside `ignore`.
    Values are shown for at most three keys (show_values=False for configs with hidden keys)."""
    import yaml

    if not recorded.is_file():
        return
    try:
        old = yaml.safe_load(recorded.read_text()) or {}  # a header of '#' lines is a YAML comment
    except yaml.YAMLError as e:
        raise ConfigError(f"{recorded}: unreadable config ({e}); the folder's run cannot be checked, {hint}") from None
    keys = differing_keys(old, new, ignore)
    if keys and not show_values:
        raise ConfigError(f"{folder} was written by another config: {', '.join(keys)} differ; {hint}")
    if keys:
        raise ConfigError(f"{folder} was written by another config: {', '.join(keys)} differ "
                          f"({_changes(old, new, keys)}); {hint}")


def _changes(old: dict[str, Any], new: dict[str, Any], keys: list[str]) -> str:
    """`key: old -> new` for the first three differing keys, and how many more."""
    a, b = flatten(old), flatten(new)
    shown = "; ".join(f"{k}: {_show(a.get(k, _MISSING))} -> {_show(b.get(k, _MISSING))}" for k in keys[:3])
    return shown + (f" (and {len(keys) - 3} more)" if len(keys) > 3 else "")


def refuse_unrecorded(folder: Path, recorded: Path, has_outputs: bool, hint: str) -> None:
    """ConfigError if `folder` holds outputs but no recorded config."""
    if has_outputs and not recorded.is_file():
        raise ConfigError(f"{folder} holds outputs but no {recorded.name}: which config wrote them is unknown; {hint}")


HAND_MODELS_FILE = "hand_models.yaml"  # {hand uid: digest of its description, URDF and meshes}


def refuse_changed_hands(recorded: Path, digests: dict[str, str], folder: Path, hint: str) -> None:
    """ConfigError if `recorded` (a YAML {uid: digest}) gives another digest for a hand in
    `digests`: the hand model changed since the folder was written (its rest pose, limits, gains,
    particles, primitives, URDF or meshes), so new episodes would not be of the hand the old ones
    are. A hand the file does not list (a folder from before digests were recorded, or a hand new to
    the run: its config difference is reported by the config check) is not refused here."""
    from crosshand.core.config import read_yaml

    if not recorded.is_file():
        return
    old = read_yaml(recorded)  # a damaged record is a ConfigError naming the file
    changed = sorted(uid for uid, d in digests.items() if uid in old and old[uid] != d)
    if changed:
        raise ConfigError(f"{folder} was written with other hand models of {', '.join(changed)} (their description, "
                          f"URDF or meshes changed since; {recorded.name} records the old digests): new episodes "
                          f"would mix two hands under one name; {hint}")


def hand_models_text(recorded: Path, digests: dict[str, str]) -> str:
    """The YAML to record: the folder's earlier hands (kept, so a run over fewer hands forgets none)
    updated with this run's."""
    import yaml

    from crosshand.core.config import read_yaml

    old = read_yaml(recorded) if recorded.is_file() else {}
    return yaml.safe_dump({**old, **digests}, sort_keys=True)


ENV_CONFIGS_FILE = "env_configs.yaml"  # {task: {hand: resolved env config}}


def refuse_changed_envs(recorded: Path, configs: dict[str, dict[str, Any]], folder: Path, hint: str,
                        show_values: bool = True) -> None:
    """ConfigError if `recorded` holds another resolved env config for a (task, hand) of `configs`:
    the preset file or the env's code defaults changed since the folder was written (e.g. how the
    dough settles), so new episodes would come from another scene than the old ones. A (task, hand)
    the record lacks (a folder from before the record, or new to the run) is not refused here."""
    from crosshand.core.config import read_yaml

    if not recorded.is_file():
        return
    old = read_yaml(recorded)  # a damaged record is a ConfigError naming the file
    for task, by_hand in sorted(configs.items()):
        for hand, new in sorted(by_hand.items()):
            before = (old.get(task) or {}).get(hand) if isinstance(old.get(task), dict) else None
            if before is None:
                continue
            keys = differing_keys(before, new)
            if not keys:
                continue
            shown = (_changes(before, new, keys) if show_values else
                     "values not shown" + (f" (and {len(keys) - 3} more)" if len(keys) > 3 else ""))
            raise ConfigError(f"{folder} was written with another {task} env for {hand}: {', '.join(keys[:8])} "
                              f"differ ({shown}; the preset file or the env's defaults changed since, "
                              f"{recorded.name} records the old one): new episodes would mix two scenes; {hint}")


def env_configs_text(recorded: Path, configs: dict[str, dict[str, Any]]) -> str:
    """The YAML to record: the folder's earlier (task, hand) entries kept, this run's updated."""
    import yaml

    from crosshand.core.config import read_yaml

    old = read_yaml(recorded) if recorded.is_file() else {}
    merged = {t: dict(v) for t, v in old.items() if isinstance(v, dict)}
    for task, by_hand in configs.items():
        merged.setdefault(task, {}).update(by_hand)
    return yaml.safe_dump(merged, sort_keys=True)
