"""Render throughput: `python bench/render.py [--points 100000] [--frames 100] [--workers 2]`.

Renders a moving blob of N particles coloured by a scalar (with colour bar) over a floor grid,
renders it once without files, then again writing PNG frames, then a GIF, to a temporary folder, and prints the time of each stage. A timing,
not a test: run it on the machine you want numbers for.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from crosshand.sim.render import CameraConfig, floor_grid, render_sequence, scalar_colors, write_gif

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--out", type=Path, default=None, help="keep outputs here (default: a temp dir, removed)")
    a = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    base = rng.normal(size=(a.points, 3)) * [0.04, 0.04, 0.02] + [0.0, 0.0, 0.03]
    t = np.linspace(0.0, 1.0, a.frames)[:, None, None]
    pts = base[None] + t * np.array([0.05, 0.0, 0.0])  # [T, N, 3]
    pts[..., 2] *= 1.0 - 0.5 * t[..., 0]  # squash over time
    rgb, bar = scalar_colors(base[:, 2], cmap="viridis", label="height [m]")
    cam = CameraConfig(target=(0.02, 0.0, 0.02), distance=0.35, width=a.width, height=a.height)
    floor = floor_grid(0.15, 0.03, camera=cam)

    out = a.out or Path(tempfile.mkdtemp(prefix="crosshand-render-bench-"))
    t0 = time.perf_counter()
    render_sequence([pts, floor], [rgb, "0.75"], cam, radii=[2, 1], colorbar=bar, workers=a.workers)
    t1 = time.perf_counter()
    frames = render_sequence([pts, floor], [rgb, "0.75"], cam, radii=[2, 1], colorbar=bar, workers=a.workers,
                             png_dir=out)
    t2 = time.perf_counter()
    write_gif(frames, out / "anim.gif", fps=20)
    t3 = time.perf_counter()
    print(f"points={a.points} frames={a.frames} image={a.width}x{a.height} workers={a.workers} "
          f"cpus={os.cpu_count()}")
    print(f"render {t1 - t0:.2f} s ({1e3 * (t1 - t0) / a.frames:.1f} ms/frame)  render+png {t2 - t1:.2f} s  "
          f"gif {t3 - t2:.2f} s  render+png+gif {t3 - t1:.2f} s  out={a.out or '(temp, removed)'}")
    if a.out is None:
        import shutil

        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
