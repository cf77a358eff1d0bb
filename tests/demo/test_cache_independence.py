"""The demo's data never depend on what $CROSSHAND_CACHE holds.

The cache keeps derived data by content hash: generated hands (URDF + meshes), hand surface
particles, convex pieces, collider meshes and their baked SDFs. A cold run computes them and
writes them; a warm run reads them back. Each is a numpy array written to npz (or a URDF/OBJ text)
and read back unchanged, so a small generate run must write bit-identical episodes from an empty
cache and from the cache that run filled: bitwise equality is the right comparison (pure file
round trips and deterministic numerics), not a tolerance.

What is not compared: the episodes' `config` attributes and label files' copies of the config,
which name the output folder (each run writes its own).

Two runs in fresh interpreters, so no in-process cache (lru caches of hand descriptions and
particles, a pooled compiled engine) can carry the first run's values into the second.
Taichi's CPU kernels add float32 contributions with atomics from several threads in an order that
varies from run to run (two runs of the same process on the same caches differ by ~1e-6 m after a
few frames), so the plasticine run uses one Taichi thread: the comparison then says whether the
cache changed anything, and nothing else.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# A small demo data step: the demo's own generate configs (crosshand.pipeline.data), shrunk.
CHILD = r"""
import dataclasses, sys
from pathlib import Path
from crosshand.pipeline import data
from crosshand.pipeline.config import DemoConfig
from crosshand.sim.generate import run as generate

out, which = Path(sys.argv[1]), sys.argv[2]
cfg = DemoConfig(progress=False)
cfg.sim.hands, cfg.sim.episodes, cfg.sim.steps_per_primitive = ["ability"], 1, 2
cfg.measured.episodes, cfg.measured.primitives, cfg.measured.steps_per_primitive = 2, 1, 2
if which == "push":    # rigid box pushing: SAPIEN only; a robot hand and the generated human hand
    g = data.sim_generate_config(cfg, out)
    runs = [dataclasses.replace(g, tasks=["push"], hands=["ability", "human"], batch=1)]
else:                  # the measured domain on the demo's plasticine scene (MPM, colliders, cameras)
    runs = [dataclasses.replace(data.measured_generate_config(cfg, out), batch=2)]
for g in runs:
    s = generate(g)
    assert not s.failures, s.failures
"""


def _generate(out: Path, cache: Path, which: str) -> None:
    env = dict(os.environ, CROSSHAND_CACHE=str(cache), TI_CPU_MAX_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", CHILD, str(out), which], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]


def _episodes(root: Path) -> dict[str, dict[str, np.ndarray]]:
    """{episode file: {dataset path: array}} of every h5 file under root."""
    import h5py

    out: dict[str, dict[str, np.ndarray]] = {}
    for f in sorted(root.rglob("*.h5")):
        arrays: dict[str, np.ndarray] = {}
        with h5py.File(f, "r") as h:
            h.visititems(lambda name, obj: arrays.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        out[str(f.relative_to(root))] = arrays
    return out


def _labels(root: Path) -> dict[str, dict]:
    """Label files without their copy of the config (it names the output folder)."""
    out = {}
    for f in sorted(root.rglob("*-*.json")):
        lab = json.loads(f.read_text())
        lab.get("labels", lab).pop("config", None)
        out[str(f.relative_to(root))] = lab
    return out


def _assert_same_data(a: Path, b: Path) -> None:
    ea, eb = _episodes(a), _episodes(b)
    assert ea and set(ea) == set(eb)
    for name in ea:
        assert set(ea[name]) == set(eb[name]), name
        for key, x in ea[name].items():
            y = eb[name][key]
            assert x.dtype == y.dtype and x.shape == y.shape, (name, key)
            assert np.array_equal(x, y), (f"{name}:{key} differs between an empty and a pre-filled cache: "
                                          f"max |diff| {np.max(np.abs(x.astype(float) - y.astype(float)))}")
    assert _labels(a) == _labels(b)


def _cold_then_warm(tmp_path: Path, which: str) -> None:
    cache = tmp_path / "cache"
    _generate(tmp_path / "cold", cache, which)
    written = sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file())
    assert written, "the cold run cached nothing: the comparison would not test the cache"
    _generate(tmp_path / "warm", cache, which)
    # the warm run found everything it needed: it wrote no new entry
    assert sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file()) == written
    _assert_same_data(tmp_path / "cold", tmp_path / "warm")


def test_push_data_are_the_same_from_an_empty_and_a_filled_cache(tmp_path):
    """Generated human hand (URDF + meshes) and both hands' surface particles, cold vs cached."""
    _cold_then_warm(tmp_path, "push")
    assert any("human" in p.name for p in (tmp_path / "cache" / "hands").iterdir())


@pytest.mark.slow
def test_measured_plasticine_data_are_the_same_from_an_empty_and_a_filled_cache(tmp_path):
    """The demo's measured domain: also the collider meshes and baked SDFs, the MPM solve and the
    depth cameras (two cold compiles of the human hand's plasticine scene: minutes)."""
    _cold_then_warm(tmp_path, "measured")
    assert list((tmp_path / "cache" / "sdf").glob("*.npz"))


def test_the_compare_catches_a_changed_value(tmp_path):
    """The comparison itself: one float32 ulp in one particle coordinate is a difference."""
    import h5py

    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        with h5py.File(tmp_path / name / "e.h5", "w") as h:
            h["object/particles"] = np.full((2, 3), 0.05, np.float32)
    with h5py.File(tmp_path / "b" / "e.h5", "a") as h:
        x = h["object/particles"][()]
        x[1, 2] = np.nextafter(x[1, 2], np.float32(1))
        h["object/particles"][...] = x
    with pytest.raises(AssertionError, match="object/particles"):
        _assert_same_data(tmp_path / "a", tmp_path / "b")
