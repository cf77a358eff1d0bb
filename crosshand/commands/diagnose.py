"""`crosshand diagnose <compare|localise|attribute|report|add|threeway|regenerate|bench> ...`

Compare a simulator model with measured episodes (h5, domain=real), localise the excess error,
attribute it to a missing effect (or say it is unexplained), write an HTML report, add the
accepted effect to the model config, and run the hidden-effect benchmark. See docs/diagnose.md.

    crosshand diagnose compare   --model configs/diagnose/tiny.yaml --data runs/measured/ --window 4
    crosshand diagnose localise  --model configs/diagnose/tiny.yaml --data runs/measured/
    crosshand diagnose attribute --model configs/diagnose/tiny.yaml --data runs/measured/ --out runs/diag
    crosshand diagnose report    --model configs/diagnose/tiny.yaml --data runs/measured/ --attribution runs/diag/attribution.json --out runs/diag/report.html
    crosshand diagnose add       --model configs/diagnose/tiny.yaml --attribution runs/diag/attribution.json --out runs/diag/model_fixed.yaml
    crosshand diagnose threeway  --model runs/diag/model_fixed.yaml --world-model runs/train/checkpoints/best.pt --data runs/measured/
    crosshand diagnose regenerate --model runs/diag/model_fixed.yaml --data runs/measured/ --out runs/regenerated
    crosshand diagnose bench     --size small --out runs/diagnose_bench

threeway: the world model vs the measurements, the simulator vs the measurements and the world model
vs the simulator, with the reading (a learning error or missing physics); regenerate: the measured
hand motions replayed through the simulator model as simulated episodes to retrain the world model on.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HELP = "compare a model with measurements, find the missing effect, add it, report (and the benchmark)"


def _attribute_config(args: argparse.Namespace):
    from crosshand.diagnose.attribute import AttributeConfig
    from crosshand.diagnose.bootstrap import BootstrapConfig

    cfg = AttributeConfig(fitter=args.fitter, numerical_grid=not args.no_grid_check)
    if args.bootstrap_refits is not None:
        cfg.bootstrap = BootstrapConfig(refits=args.bootstrap_refits)
    cfg.bootstrap.validate()          # a bad count is refused before anything is simulated
    return cfg


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crosshand diagnose", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, help_ in (("compare", "residuals of the model against the measurements"),
                        ("localise", "region x phase table of excess error, temporal signatures"),
                        ("attribute", "fit and test every missing library effect"),
                        ("report", "self-contained HTML report")):
        q = sub.add_parser(name, help=help_)
        q.add_argument("--model", required=True, help="model YAML (configs/diagnose/*.yaml)")
        q.add_argument("--data", required=True, nargs="+", help="episode files or folders (h5)")
        q.add_argument("--window", type=int, default=4, help="frames per re-initialised window (0: none)")
        q.add_argument("--out", default=None, help="output file or folder")
        q.add_argument("--arch", default="cpu", choices=["auto", "cpu", "cuda"])
        if name in ("attribute", "report"):
            q.add_argument("--fitter", default="gauss_newton", choices=["gauss_newton", "cma"])
            q.add_argument("--no-grid-check", action="store_true",
                           help="skip the grid-resolution pseudo-effect (a second compiled engine at half the cell)")
            q.add_argument("--bootstrap-refits", type=int, default=None,
                           help="synthetic copies refitted to correct the reported parameters' bias under the "
                                "sensor noise (parametric bootstrap; default 4, 0: off)")
        if name == "report":
            q.add_argument("--attribution", default=None, help="attribution.json (else attribute runs first)")
    for name, help_ in (("threeway", "world model vs measurement, simulator vs measurement, world model vs simulator"),
                        ("regenerate", "simulated episodes of the measured hand motions, for retraining")):
        q = sub.add_parser(name, help=help_)
        q.add_argument("--model", required=True, help="simulator model YAML (e.g. the one `add` wrote)")
        q.add_argument("--data", required=True, nargs="+", help="measured episode files or folders (h5)")
        q.add_argument("--arch", default="cpu", choices=["auto", "cpu", "cuda"])
        if name == "threeway":
            q.add_argument("--world-model", required=True, help="world-model checkpoint (.pt)")
            q.add_argument("--out", default="runs/diagnose/threeway.json")
        else:
            q.add_argument("--out", required=True, help="folder for the simulated episodes")
    a = sub.add_parser("add", help="write the model with the accepted effects and fitted parameters")
    a.add_argument("--model", required=True)
    a.add_argument("--attribution", required=True)
    a.add_argument("--out", required=True, help="new model YAML")
    b = sub.add_parser("bench", help="hidden-effect benchmark: sealed datasets, the whole loop, DIAGNOSE.md's figures")
    b.add_argument("--size", default="tiny", choices=["test", "tiny", "tiny_levels", "small", "full"])
    b.add_argument("--out", default="runs/diagnose_bench")
    b.add_argument("--model", default=None, help="base model YAML (default: configs/diagnose/tiny.yaml)")
    b.add_argument("--arch", default="cpu", choices=["auto", "cpu", "cuda"])
    b.add_argument("--bootstrap-refits", type=int, default=None,
                   help="bias-correction refits per accepted model (default: the size's; 0: off)")
    b.add_argument("--first", default=None,
                   help="comma-separated dataset names to run first, in this order (the rest follow in the "
                        "size's order): a resumed run that cannot finish chooses the figures it covers")
    return p


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.cmd == "add":
        from crosshand.core.config import save_config
        from crosshand.diagnose.library import apply_to_model
        from crosshand.diagnose.model import load_model
        from crosshand.diagnose.session import read_attribution

        model = load_model(args.model)
        att = read_attribution(args.attribution)
        # the accepted effects with their fitted parameters, and the base parameters refitted with them
        new = apply_to_model(model, att["final_overrides"])
        save_config(new, args.out)
        names = ", ".join(a["candidate"] for a in att["accepted"]) or "none (only the base parameters refitted)"
        print(f"accepted effects: {names} -> {args.out}")
        return 0
    from crosshand.sim import backend

    backend.init(args.arch)
    if args.cmd == "bench":
        from crosshand.diagnose.benchmark.run import run_benchmark

        for line in run_benchmark(args.size, Path(args.out), args.model, bootstrap_refits=args.bootstrap_refits,
                                  first=args.first.split(",") if args.first else None):
            print(line)
        return 0
    from crosshand.diagnose import noise_floor as nf
    from crosshand.diagnose.compare import compare
    from crosshand.diagnose.localise import localise
    from crosshand.diagnose.replay import Replay
    from crosshand.diagnose.session import jsonable, load, write_json

    model, ms = load(args.model, args.data)
    replay = Replay(model, ms)
    if args.cmd == "regenerate":
        from crosshand.diagnose.world_model import regenerate

        paths = regenerate(replay, {}, list(range(len(ms))), Path(args.out))
        print(f"{len(paths)} simulated episode(s) of {Path(args.model).name} -> {args.out}")
        return 0
    floor = nf.pooled([nf.estimate(m) for m in ms])
    if args.cmd == "threeway":
        from crosshand.diagnose.world_model import three_way
        from crosshand.learn.checkpoint import load_world_model

        ckpt = Path(args.world_model)
        if not ckpt.is_file():
            from crosshand.core.errors import ConfigError

            raise ConfigError(f"{ckpt}: no such world-model checkpoint")
        wm = load_world_model(ckpt).eval()
        tw = three_way(replay, {}, wm, list(range(len(ms))), floor.sigma)
        write_json(Path(args.out), tw.to_json())
        print(f"world model vs measurement {np.mean(tw.world_model_loss):.2f}, simulator vs measurement "
              f"{np.mean(tw.simulator_loss):.2f} (x the noise floor squared), world model vs simulator "
              f"{np.mean(tw.world_model_vs_simulator):.2f} floors: {tw.verdict} -> {args.out}")
        return 0
    if args.cmd == "compare":
        c = compare(replay, window=args.window, floor=floor)
        s = c.summary()
        out = Path(args.out or "runs/diagnose/compare.json")
        write_json(out, s)
        print(f"{len(ms)} episode(s): RMS {s['rms_m'] * 1000:.3f} mm, excess {s['excess']:.2f} x the noise floor "
              f"({s['noise_floor_m'] * 1000:.3f} mm, {s['noise_floor_source']}) -> {out}")
        return 0
    if args.cmd == "localise":
        loc = localise(compare(replay, window=0, floor=floor), replay.floor_z)
        out = Path(args.out or "runs/diagnose/localise.json")
        write_json(out, loc)
        for k, v in loc["table"].items():
            if v["excess"] is not None:
                print(f"{k:<28} excess {v['excess']:.2f}  ({v['n']} points)")
        print(f"top: {loc['top']}; growth exponent {loc['growth_exponent']}; peak lag {loc['peak_lag_frames']} frames -> {out}")
        return 0
    from crosshand.diagnose.attribute import attribute

    if args.cmd == "attribute":
        att = attribute(replay, floor, _attribute_config(args))
        out = Path(args.out or "runs/diagnose") / "attribution.json"
        write_json(out, att.to_json())
        print(f"{att.answer} -> {out}")
        return 0
    # report
    from crosshand.diagnose.report import render
    from crosshand.diagnose.session import read_attribution

    if args.attribution:
        att_json = read_attribution(args.attribution)
        att = _AttributionView(att_json)
    else:
        att = attribute(replay, floor, _attribute_config(args))
        att_json = jsonable(att.to_json())
    before = compare(replay, params=_base_params(att_json), window=args.window, floor=floor)
    after = compare(replay, params=att_json["final_overrides"], window=0, floor=floor) if att_json["accepted"] else None
    out = Path(args.out or "runs/diagnose/report.html")
    out.parent.mkdir(parents=True, exist_ok=True)
    render(out, f"Diagnosis of {len(ms)} episode(s) against {Path(args.model).name}", before,
           localise(before, replay.floor_z), att, after, localise(after, replay.floor_z) if after else None)
    print(f"{att.answer} -> {out}")
    return 0


class _AttributionView:
    """An attribution read back from JSON, with the attributes the report uses."""

    def __init__(self, data: dict):
        self.__dict__.update(data)


def _base_params(att: dict) -> dict:
    return dict(att["base_fit"]["parameters"])
