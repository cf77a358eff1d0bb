"""Floor-friction identifiability against grid resolution.

The plasticine press scene (configs/sim/plasticine_press.yaml: a 5 cm von Mises cube squashed to
about half its height by a descending plate) in five scenes that differ only in the floor's
Coulomb coefficient, 0.3 / 0.6 / 2 / 10 and a control at 0.6 again (its distance to scene 1 is
the numerical floor: on CUDA the atomics sum in another order every run). Per grid spacing dx:
how far the final particles lie from the mu = 0.6 scene's (mean over all and over the bottom
layer, max), against the stand-in depth camera's per-point noise sigma_a + sigma_b z^2 at its
0.655 m range (configs/data/real_standin.yaml), and the base's half-width.

    python bench/floor_friction.py --arch cpu 0.01 0.005 0.0025
"""
from __future__ import annotations

import argparse
import time

import numpy as np

MUS = [0.3, 0.6, 2.0, 10.0, 0.6]
PRESET = "configs/sim/plasticine_press.yaml"
SIGMA = 2.0e-4 + 4.7e-3 * 0.655 ** 2  # [m] per point, the stand-in's D435-like sensor at 0.655 m


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dx", nargs="+", type=float, help="grid spacings [m]")
    p.add_argument("--arch", default="cpu")
    args = p.parse_args()
    from crosshand.sim import backend
    from crosshand.sim.scene import build_state, load_scene_config, run_scene

    print("arch", backend.init(args.arch), flush=True)
    for dx in args.dx:
        n = int(round(0.192 / dx))                   # the preset's box: 24 cells of 8 mm
        dt = min(2.5e-4, 2.5e-4 * dx / 0.008)        # the elastic CFL scales with dx
        lo = [0.092 - n * dx / 2, 0.092 - n * dx / 2, 0.024 - 3 * dx]  # the floor stays at z = 0.024 m
        cfg = load_scene_config(PRESET, [f"grid.res=[{n},{n},{n}]", f"grid.dx={dx}", f"grid.lo={lo}", f"dt={dt}",
                                         f"substeps_per_frame={int(round(0.02 / dt))}", f"batch={len(MUS)}",
                                         f"params={{floor.friction: {MUS}}}"])
        x0 = build_state(cfg)
        last: dict = {}
        t0 = time.time()
        run_scene(cfg, None, progress=False, on_frame=lambda k, st: last.update(st=st))
        st = last["st"]
        z0 = x0.x[0][x0.active[0]][:, 2]
        bottom = z0 < z0.min() + dx / 2
        X = [st.x[b][st.active[b]] for b in range(len(MUS))]
        print(f"dx {dx * 1e3:.1f} mm: {int(x0.active[0].sum())} particles/scene, {time.time() - t0:.0f} s; "
              f"sensor sigma {SIGMA * 1e3:.2f} mm", flush=True)
        for b, mu in enumerate(MUS):
            d = np.linalg.norm(X[b] - X[1], axis=1)
            half = np.percentile(np.abs(X[b][bottom][:, :2] - X[b][bottom][:, :2].mean(0)), 99)
            tag = " (control)" if b == len(MUS) - 1 else ""
            print(f"  mu {mu:5.1f}{tag}: |x - x(0.6)| mean {d.mean() * 1e3:.3f} mm, bottom {d[bottom].mean() * 1e3:.3f} mm "
                  f"({d[bottom].mean() / SIGMA:.2f} sigma), max {d.max() * 1e3:.3f} mm; base half-width {half * 1e3:.2f} mm",
                  flush=True)


if __name__ == "__main__":
    main()
