"""Atomic file writes: write a temporary file in the destination folder, fsync it, rename it.

`os.replace` within one filesystem is atomic, so a reader (or a resumed run) sees either the old
file or the complete new one, never a partial one. The temporary file lives in the same folder
(a rename across filesystems would be a copy) and its name says who wrote it:

    .<final name>.<host>.<pid>.<token>.tmp

It starts with a dot and ends in `.tmp`, so globs such as `*.h5` or `*.png` never pick it up, and a
resumed run can tell a stale leftover of a killed writer (same host, pid no longer alive, or older
than a cut-off) from the live file of a concurrent writer.
"""
from __future__ import annotations

import os
import re
import secrets
import socket
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

TEMP_SUFFIX = ".tmp"
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<host>[A-Za-z0-9\-]+)\.(?P<pid>\d+)\.(?P<token>[0-9a-f]{8})\.tmp$")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9\-]", "-", socket.gethostname()) or "host"


def temp_path_for(final: str | os.PathLike) -> Path:
    """A fresh temporary path beside `final`, named after its writer (host, pid)."""
    final = Path(final)
    return final.with_name(f".{final.name}.{_host()}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")


@dataclass(frozen=True)
class TempFileInfo:
    path: Path
    final_name: str
    host: str
    pid: int


def parse_temp_path(path: str | os.PathLike) -> TempFileInfo | None:
    """The writer of a temporary file made by `temp_path_for`, or None if `path` is not one."""
    p = Path(path)
    m = _TEMP_RE.match(p.name)
    if not m:
        return None
    return TempFileInfo(p, m["name"], m["host"], int(m["pid"]))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def is_stale_temp(path: str | os.PathLike, max_age_s: float = 3600.0) -> bool:
    """True for a temporary file whose writer is gone: same host and dead pid, or older than max_age_s.

    A temp file of a live writer on this host is never stale, however old; one from another host
    (a shared filesystem) is stale only by age, since its pid cannot be checked from here.
    """
    info = parse_temp_path(path)
    if info is None:
        return False
    if info.host == _host():
        return not _pid_alive(info.pid)
    try:
        age = time.time() - Path(path).stat().st_mtime
    except FileNotFoundError:
        return False
    return age > max_age_s


def fsync_file(path: str | os.PathLike) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: str | os.PathLike) -> None:
    """Persist a rename: fsync the directory entry (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(final: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is fsynced and renamed onto `final`.

    On an exception the temporary file is removed and `final` (old content or absence) is left
    untouched. A hard kill (SIGKILL, power loss) leaves only the temporary file, which
    `is_stale_temp` recognises later.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path_for(final)
    try:
        yield tmp
        fsync_file(tmp)
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(final.parent)


def write_bytes_atomic(final: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(final) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return Path(final)
