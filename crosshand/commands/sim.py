"""`crosshand sim run --config configs/sim/<scene>.yaml [key=value ...] --out <dir>`

Runs an MLS-MPM scene (crosshand.sim.scene.SceneConfig) and writes into --out: config.yaml (the resolved
config), states/frame_XXXX.npz (exact MPMState), ply/frame_XXXX_scene_YY.ply, frames/*.png and
animation.gif. An --out folder written by another config is refused, naming the differing keys. Overrides are dotted keys, e.g. `dt=2e-4 materials.plasticine.yield_stress=3e3`.
`crosshand sim params --config <yaml>` lists the run-time parameters and effects of a scene.
"""
from __future__ import annotations

import argparse
from pathlib import Path

HELP = "run an MLS-MPM scene from a YAML config (states, PLY, PNG frames, GIF)"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crosshand sim", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate a scene and write its outputs")
    r.add_argument("--config", required=True, help="scene YAML (configs/sim/*.yaml)")
    r.add_argument("--out", default=None, help="output folder (default runs/sim/<config name>)")
    r.add_argument("--arch", default="auto", choices=["auto", "cpu", "cuda"], help="taichi backend")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("overrides", nargs="*", help="dotted key=value overrides")
    q = sub.add_parser("params", help="list the scene's materials, effects and run-time parameters")
    q.add_argument("--config", required=True)
    q.add_argument("overrides", nargs="*")
    return p


def check_out_folder(cfg, out: Path) -> None:
    """An output folder belongs to one resolved scene config: a folder whose config.yaml differs is
    refused naming the keys (its frames would stay beside the new ones), and so is a non-empty
    folder without one. The same config again rewrites the same files."""
    import yaml

    from crosshand.core.config import config_to_yaml
    from crosshand.sim.generate.run_folder import refuse_other_config, refuse_unrecorded

    hint = "use another --out, or delete the folder"
    refuse_unrecorded(out, out / "config.yaml", out.is_dir() and any(out.iterdir()), hint)
    refuse_other_config(out / "config.yaml", yaml.safe_load(config_to_yaml(cfg)), out, (), hint)


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    from crosshand.sim.scene import load_scene_config

    cfg = load_scene_config(args.config, args.overrides)
    if args.cmd == "params":
        for name, m in cfg.materials.items():
            print(f"material {name} ({m.key}; Jp: {m.JP_MEANING})")
            for p in m.PARAMS:
                print(f"  {name}.{p} = {getattr(m, p)} [{m.UNITS.get(p, '')}]")
        for name, e in cfg.effects.items():
            print(f"effect {name} ({e.key}, stage {e.STAGE}, active {e.active}, off {e.off_values()})")
            for p in e.PARAMS:
                print(f"  {name}.{p} = {getattr(e, p)} [{e.UNITS.get(p, '')}]")
        return 0

    out = Path(args.out) if args.out else Path("runs") / "sim" / Path(args.config).stem
    check_out_folder(cfg, out)  # before taichi starts: a refused run changes nothing

    from crosshand.sim import backend
    from crosshand.sim.scene import run_scene

    arch = backend.init(args.arch)
    summary = run_scene(cfg, out, progress=not args.no_progress)
    print(f"{summary['scenes']} scene(s), {summary['particles']} particles, {summary['substeps']} substeps in "
          f"{summary['wall_s']:.1f} s ({summary['particle_substeps_per_s']:.3g} particle-substeps/s, {arch}, "
          f"kernel compilation included) -> {out}")
    return 0
