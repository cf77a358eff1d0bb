"""Datasets on disk: folders of episode files, named so that a killed generation run can resume.

    <root>/<embodiment>/<task>/<embodiment>-<task>-<index:06d>.h5

Embodiment and task names are letters, digits and '_' (no '-'), so file stems are unique across a
dataset (label files are keyed by stem) and parse back. Resuming: a run computes the path of
every episode it owes, skips those in `completed_episodes(root)`, and writes the rest with
`write_episode` (atomic, so a path that exists is a whole episode).
"""
from __future__ import annotations

import functools
import glob
import logging
import os
import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from crosshand.core.errors import SchemaError
from crosshand.core.atomic import TEMP_SUFFIX, is_stale_temp, parse_temp_path

log = logging.getLogger(__name__)
EPISODE_SUFFIX = ".h5"
_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_STEM = re.compile(r"^(?P<embodiment>[A-Za-z0-9_]+)-(?P<task>[A-Za-z0-9_]+)-(?P<index>\d{6,})$")


def _check_name(value: str, what: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise SchemaError(f"{what} {value!r} must be a non-empty name of letters, digits and '_' "
                          f"(it is part of episode file names)")
    return value


def episode_path(root: str | os.PathLike, embodiment: str, task: str, index: int) -> Path:
    """The file of episode `index` of (embodiment, task) under a dataset root."""
    _check_name(embodiment, "embodiment")
    _check_name(task, "task")
    if not isinstance(index, int) or index < 0:
        raise SchemaError(f"episode index must be an int >= 0, got {index!r}")
    return Path(root) / embodiment / task / f"{embodiment}-{task}-{index:06d}{EPISODE_SUFFIX}"


def parse_episode_path(path: str | os.PathLike) -> tuple[str, str, int] | None:
    """(embodiment, task, index) of a file named by episode_path, else None."""
    p = Path(path)
    m = _STEM.match(p.stem) if p.suffix == EPISODE_SUFFIX else None
    return (m["embodiment"], m["task"], int(m["index"])) if m else None


def _is_episode_file(p: Path) -> bool:
    return p.is_file() and p.suffix == EPISODE_SUFFIX and not p.name.startswith(".")


def list_episodes(glob_or_dir: str | os.PathLike) -> list[Path]:
    """Episode files of a dataset, sorted: a directory (all *.h5 below it), a glob (`**` recurses;
    directories it matches count as datasets, so `runs/data/sim/*/push` lists every hand's push
    episodes) or one file. Temporary files of unfinished writes are never listed."""
    s = os.fspath(glob_or_dir)
    p = Path(s).expanduser()
    if p.is_dir():
        return sorted(f for f in p.rglob(f"*{EPISODE_SUFFIX}") if _is_episode_file(f))
    if any(ch in s for ch in "*?["):
        found: set[Path] = set()
        for match in map(Path, glob.glob(os.path.expanduser(s), recursive=True)):
            if match.is_dir():
                found.update(f for f in match.rglob(f"*{EPISODE_SUFFIX}") if _is_episode_file(f))
            elif _is_episode_file(match):
                found.add(match)
        return sorted(found)
    if p.is_file():
        return [p]
    raise SchemaError(f"no episode files: {s} is neither a directory, a glob nor a file")


@dataclass
class CompletedEpisodes:
    """What a resumed run finds under a dataset root."""
    paths: list[Path] = field(default_factory=list)  # finished episodes (complete by atomic rename)
    removed_temp: list[Path] = field(default_factory=list)  # leftovers of killed writers, deleted
    active_temp: list[Path] = field(default_factory=list)  # temp files of writers still running, kept
    corrupt: list[Path] = field(default_factory=list)  # only with verify=True: fail the structure check

    def __contains__(self, path: object) -> bool:
        return Path(path) in set(self.paths)  # type: ignore[arg-type]


def completed_episodes(root: str | os.PathLike, remove_stale: bool = True, verify: bool = False,
                       max_temp_age_s: float = 3600.0) -> CompletedEpisodes:
    """Finished episodes under root, ignoring temporary files.

    Temp files whose writer is gone (same host and dead pid, or older than max_temp_age_s) are
    deleted (remove_stale) and reported; those of live writers are left alone. verify=True also
    opens every episode and runs the structural check, listing failures in `corrupt` (they are not
    counted as complete, so a resumed run rewrites them).
    """
    root = Path(root)
    out = CompletedEpisodes()
    if not root.exists():
        return out
    for f in sorted(root.rglob(f"*{TEMP_SUFFIX}")):
        if parse_temp_path(f) is None:
            continue
        if is_stale_temp(f, max_temp_age_s):
            if remove_stale:
                f.unlink(missing_ok=True)
                log.warning("removed stale temporary file of a killed writer: %s", f)
            out.removed_temp.append(f)
        else:
            out.active_temp.append(f)
    for f in list_episodes(root):
        if verify:
            from crosshand.core.io.reader import EpisodeFile

            try:
                EpisodeFile(f, check_data=False).close()
            except SchemaError as e:
                log.warning("episode fails the schema check, will be redone: %s", e)
                out.corrupt.append(f)
                continue
        out.paths.append(f)
    return out


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """`git describe --always --dirty --tags` of the checkout this code runs from, else
    'crosshand <package version>' (an installed wheel, or git missing)."""
    import crosshand

    repo = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=repo, capture_output=True,
                             text=True, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return f"crosshand {crosshand.__version__} git {out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return f"crosshand {crosshand.__version__}"
