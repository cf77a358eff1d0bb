"""Atomic writes: a failed or killed write never leaves a partial file at the final path."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from crosshand.core.atomic import atomic_path, is_stale_temp, parse_temp_path, temp_path_for, write_bytes_atomic
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT


def test_success_replaces_and_leaves_no_temp(tmp_path):
    final = tmp_path / "sub" / "a.bin"
    write_bytes_atomic(final, b"old")
    write_bytes_atomic(final, b"new")
    assert final.read_bytes() == b"new"
    assert [p.name for p in final.parent.iterdir()] == ["a.bin"]


def test_exception_mid_write_keeps_previous_content(tmp_path):
    final = tmp_path / "a.bin"
    final.write_bytes(b"previous")
    with pytest.raises(RuntimeError, match="disk on fire"):
        with atomic_path(final) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("disk on fire")
    assert final.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_temp_names_parse_and_do_not_match_globs(tmp_path):
    tmp = temp_path_for(tmp_path / "episode_000001.h5")
    info = parse_temp_path(tmp)
    assert info is not None and info.final_name == "episode_000001.h5" and info.pid == os.getpid()
    assert tmp.name.startswith(".") and tmp.name.endswith(".tmp")
    assert parse_temp_path(tmp_path / "episode_000001.h5") is None
    tmp.write_bytes(b"x")
    assert list(tmp_path.glob("*.h5")) == []
    assert not is_stale_temp(tmp)  # our own process is alive


def test_killed_writer_leaves_only_a_stale_temp(tmp_path):
    final = tmp_path / "a.bin"
    final.write_bytes(b"previous")
    code = ("import os, sys; from crosshand.core.atomic import atomic_path\n"
            f"with atomic_path({str(final)!r}) as tmp:\n"
            "    tmp.write_bytes(b'partial'); os._exit(9)\n")
    rc = subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode
    assert rc == 9
    assert final.read_bytes() == b"previous"
    temps = [p for p in tmp_path.iterdir() if p.name != "a.bin"]
    assert len(temps) == 1 and is_stale_temp(temps[0])  # writer pid is dead
