"""`crosshand demo [--out runs/demo]`: a small plasticine scene, rendered.

A 5 cm plasticine cube pressed by a plate collider (configs/sim/plasticine_press.yaml) — or, where the
collider effect is not available, dropped onto the floor (plasticine_drop.yaml) — on a 24^3 grid,
about 2k particles; writes frames/*.png, animation.gif, states and the resolved config into --out.
"""
from __future__ import annotations

import argparse
from pathlib import Path

HELP = "run a small plasticine scene and write PNG frames + a GIF (runs/demo)"

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "sim"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="crosshand demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--arch", default="cpu", choices=["auto", "cpu", "cuda"], help="taichi backend (default cpu)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides of the scene config")
    args = p.parse_args(argv)

    from crosshand.sim import backend
    from crosshand.sim.effects import Effect
    from crosshand.sim.scene import load_scene_config, run_scene

    scene = "plasticine_press" if "colliders" in Effect.get_known_choices() else "plasticine_drop"
    cfg = load_scene_config(CONFIGS / f"{scene}.yaml", args.overrides)
    arch = backend.init(args.arch)
    summary = run_scene(cfg, args.out, progress=not args.no_progress)
    out = Path(args.out)
    final = summary["final_state"]
    x = final.active_x(0)
    ext = x.max(0) - x.min(0)
    print(f"demo ({scene}): {summary['particles']} particles, {summary['substeps']} substeps, "
          f"{summary['wall_s']:.1f} s on {arch} (compilation included); final extents "
          f"{ext[0] * 100:.1f} x {ext[1] * 100:.1f} x {ext[2] * 100:.1f} cm")
    print(f"wrote {out / 'animation.gif'}, {out / 'frames'}/*.png, {out / 'states'}/*.npz, {out / 'config.yaml'}")
    return 0
