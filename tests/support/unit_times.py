"""pytest plugin: with $CROSSHAND_TEST_TIMES set to a folder, each test process appends one JSON line
per test module to `<folder>/<worker>.jsonl`: its wall time, its CPU time (user + sys of the process
and of the subprocesses it waited for, e.g. DDP ranks and Ray's daemons) and its start and end
relative to the process's start. Off (no hook does anything) when the variable is unset.

Why: the suite's budget is CPU on a shared 2-core machine, where wall times are inflated by the
others' load; per-module CPU is what orders `LONGEST_FIRST` in tests/conftest.py, and the per-worker
timeline shows where a worker idled. `python tests/support/unit_times.py <folder>` prints the table.
"""
from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path

import pytest

_ENV = "CROSSHAND_TEST_TIMES"
_T0 = time.monotonic()


def _cpu_s() -> float:
    self_ = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return self_.ru_utime + self_.ru_stime + kids.ru_utime + kids.ru_stime


class _Recorder:
    def __init__(self, folder: Path, worker: str):
        self.path = folder / f"{worker}.jsonl"
        self.module: str | None = None
        self.start_wall = self.start_cpu = 0.0
        self.tests = 0

    def begin(self, module: str) -> None:
        if module == self.module:
            return
        self.flush()
        self.module, self.tests = module, 0
        self.start_wall, self.start_cpu = time.monotonic(), _cpu_s()

    def flush(self) -> None:
        if self.module is None:
            return
        end = time.monotonic()
        row = {"module": self.module, "tests": self.tests, "cpu_s": round(_cpu_s() - self.start_cpu, 2),
               "wall_s": round(end - self.start_wall, 2), "start_s": round(self.start_wall - _T0, 2),
               "end_s": round(end - _T0, 2)}
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")
        self.module = None


_recorder: _Recorder | None = None


def pytest_configure(config) -> None:
    global _recorder
    folder = os.environ.get(_ENV)
    if not folder:
        return
    Path(folder).mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    _recorder = _Recorder(Path(folder), worker)
    with open(_recorder.path, "a") as f:
        f.write(json.dumps({"configured_s": round(time.monotonic() - _T0, 2), "cpu_s": round(_cpu_s(), 2)}) + "\n")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    # a module's fixtures are torn down inside its last test's protocol, so a module's time is the
    # sum over its tests' protocols (setup, call and teardown), measured from its first test's start
    if _recorder is not None:
        _recorder.begin(item.nodeid.split("::", 1)[0])
    yield
    if _recorder is not None:
        _recorder.tests += 1


def pytest_unconfigure(config) -> None:
    if _recorder is not None:
        _recorder.flush()
        with open(_recorder.path, "a") as f:
            f.write(json.dumps({"unconfigured_s": round(time.monotonic() - _T0, 2), "cpu_s": round(_cpu_s(), 2)}) + "\n")


def _report(folder: Path) -> None:
    rows, workers = [], {}
    for path in sorted(folder.glob("*.jsonl")):
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        mods = [r for r in lines if "module" in r]
        rows += [dict(r, worker=path.stem) for r in mods]
        ends = [r for r in lines if "unconfigured_s" in r]
        workers[path.stem] = (sum(r["cpu_s"] for r in mods), sum(r["wall_s"] for r in mods),
                              max((r["end_s"] for r in mods), default=0.0),
                              ends[-1]["unconfigured_s"] if ends else float("nan"),
                              ends[-1]["cpu_s"] if ends else float("nan"))
    rows.sort(key=lambda r: -r["cpu_s"])
    print(f"{'cpu_s':>7} {'wall_s':>7} {'tests':>5} worker  module")
    for r in rows:
        print(f"{r['cpu_s']:7.1f} {r['wall_s']:7.1f} {r['tests']:5d} {r['worker']:7} {r['module']}")
    print(f"sum over modules: {sum(r['cpu_s'] for r in rows):.1f} s CPU, {sum(r['wall_s'] for r in rows):.1f} s wall")
    for w, (cpu, wall, last, end, total_cpu) in workers.items():
        print(f"{w}: modules {cpu:.1f} s CPU / {wall:.1f} s wall, last module ends at {last:.1f} s, "
              f"process ends at {end:.1f} s with {total_cpu:.1f} s CPU")


if __name__ == "__main__":
    _report(Path(sys.argv[1]))
