"""Dataset folders: episode naming, listing, and what a resumed generation run finds."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from crosshand.core.errors import SchemaError
from crosshand.core.io import (code_version, completed_episodes, episode_path, list_episodes, parse_episode_path,
                    synthetic_episode, write_episode)
from crosshand.core.atomic import temp_path_for


def test_episode_path_convention_round_trips(tmp_path):
    p = episode_path(tmp_path, "shadow_noforearm", "plasticine", 42)
    assert p == tmp_path / "shadow_noforearm" / "plasticine" / "shadow_noforearm-plasticine-000042.h5"
    assert parse_episode_path(p) == ("shadow_noforearm", "plasticine", 42)
    assert parse_episode_path(tmp_path / "notes.h5") is None
    for bad in ("a-b", "a/b", ""):
        with pytest.raises(SchemaError, match="letters, digits and '_'"):
            episode_path(tmp_path, bad, "push", 0)
    with pytest.raises(SchemaError, match="index"):
        episode_path(tmp_path, "allegro", "push", -1)


def test_list_episodes_dir_glob_file_and_no_temp(tmp_path):
    paths = [write_episode(episode_path(tmp_path, hand, "push", i), synthetic_episode(T=2))
             for hand in ("allegro", "leap") for i in range(2)]
    temp_path_for(paths[0]).write_bytes(b"partial")  # a write in progress
    (tmp_path / "allegro" / "push" / "readme.txt").write_text("x")
    assert list_episodes(tmp_path) == sorted(paths)
    assert list_episodes(str(tmp_path / "leap" / "**" / "*.h5")) == sorted(paths[2:])
    assert list_episodes(paths[1]) == [paths[1]]
    # a glob that matches the generator's task folders lists every hand's episodes (temp file excluded)
    assert list_episodes(str(tmp_path / "*" / "push")) == sorted(paths)
    assert list_episodes(str(tmp_path / "*" / "pinch")) == []
    with pytest.raises(SchemaError, match="neither a directory, a glob nor a file"):
        list_episodes(tmp_path / "missing")


def test_completed_episodes_removes_only_stale_temps(tmp_path):
    done = write_episode(episode_path(tmp_path, "allegro", "push", 0), synthetic_episode(T=2))
    target = episode_path(tmp_path, "allegro", "push", 1)
    live = temp_path_for(target)  # this process is alive: a concurrent writer
    live.write_bytes(b"x")
    dead_pid = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout.strip()
    dead = live.with_name(live.name.replace(f".{os.getpid()}.", f".{dead_pid}."))
    dead.write_bytes(b"x")
    foreign_old = target.with_name(f".{target.name}.otherhost.123.0123abcd.tmp")
    foreign_old.write_bytes(b"x")
    os.utime(foreign_old, (time.time() - 7200, time.time() - 7200))
    foreign_new = target.with_name(f".{target.name}.otherhost.124.0123abce.tmp")
    foreign_new.write_bytes(b"x")

    res = completed_episodes(tmp_path)
    assert res.paths == [done] and done in res
    assert sorted(res.removed_temp) == sorted([dead, foreign_old])
    assert sorted(res.active_temp) == sorted([live, foreign_new])
    assert live.exists() and foreign_new.exists() and not dead.exists() and not foreign_old.exists()


def test_completed_episodes_verify_flags_corrupt(tmp_path):
    good = write_episode(episode_path(tmp_path, "allegro", "push", 0), synthetic_episode(T=2))
    bad = episode_path(tmp_path, "allegro", "push", 1)
    bad.write_bytes(good.read_bytes()[:100])
    assert completed_episodes(tmp_path).paths == [good, bad]  # default: trusts atomic renames
    res = completed_episodes(tmp_path, verify=True)
    assert res.paths == [good] and res.corrupt == [bad]


def test_completed_episodes_of_missing_root_is_empty(tmp_path):
    assert completed_episodes(tmp_path / "nothing").paths == []


def test_code_version_names_the_package():
    assert code_version().startswith("crosshand ")
