"""The paper's Table I: model-based control of plasticine reshaping on the Ability hand and the XHand.

For each method (a co-trained checkpoint, a human-only checkpoint, and the simulator itself as
the oracle dynamics), each hand and each target letter (X, R, T, A), `--trials` closed-loop runs
of `crosshand plan` (plan/closed_loop.py) from different dough seeds; the final Chamfer distance
and exact EMD to the target, mean +- the 95 % confidence half-width (Student t, n - 1 dof) over
the letters x trials, x 1e-3 (metres, as the paper prints them). Runs are resumable: each trial
writes its own metrics.json under --out and is skipped when it exists.

    python bench/table1.py --preset configs/plan/tiny.yaml --cotrain runs/cotrain/best.pt \\
        --human runs/human/best.pt --trials 5 --out runs/table1
    python bench/table1.py --preset configs/plan/tiny.yaml --trials 1 --out runs/table1   # oracle row only

Paper (real robots, 20 runs per cell): co-train CD 6.95 +- 0.10 / 6.85 +- 0.13, EMD 4.92 +- 0.13 /
4.78 +- 0.15; human-only CD 7.15 +- 0.12 / 7.22 +- 0.19, EMD 5.23 +- 0.17 / 5.18 +- 0.22 (Ability / XHand).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

LETTERS = ("X", "R", "T", "A")
HANDS = ("ability", "xhand")


def ci95(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95 % interval, Student t with n - 1 degrees of freedom); n = 1: nan."""
    from scipy import stats

    v = np.asarray(values, np.float64)
    if len(v) < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))


def run_trial(preset: str, overrides: list[str], out: Path) -> dict:
    from crosshand.core.config import load_config
    from crosshand.plan.closed_loop import PlanRunConfig, run

    done = out / "metrics.json"
    if done.is_file():
        return json.loads(done.read_text())
    cfg = load_config(PlanRunConfig, preset, [*overrides, f"out={out}", "gif=false"])
    return run(cfg, progress=False)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="configs/plan/tiny.yaml", help="the closed-loop config every trial starts from")
    ap.add_argument("--cotrain", help="checkpoint co-trained on human + simulated hands")
    ap.add_argument("--human", help="checkpoint trained on human data only")
    ap.add_argument("--no-oracle", action="store_true", help="skip the simulator-oracle row")
    ap.add_argument("--hands", nargs="+", default=list(HANDS))
    ap.add_argument("--letters", nargs="+", default=list(LETTERS))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--out", default="runs/table1")
    ap.add_argument("overrides", nargs="*", help="dotted overrides of the preset for every trial")
    a = ap.parse_args(argv)

    methods = [(n, p) for n, p in (("co-train", a.cotrain), ("human only", a.human)) if p]
    if not a.no_oracle:
        methods.append(("simulator oracle", "simulator"))
    if not methods:
        print("nothing to run: give --cotrain / --human checkpoints or leave the oracle on", file=sys.stderr)
        return 1
    out = Path(a.out)
    rows = []
    for method, dyn in methods:
        for hand in a.hands:
            cd, emd, cd0, emd0 = [], [], [], []
            for letter in a.letters:
                for trial in range(a.trials):
                    tag = f"{method.replace(' ', '_')}/{hand}/{letter}/{trial}"
                    m = run_trial(a.preset, [*a.overrides, f"hand={hand}", f"target.letter={letter}",
                                             f"dynamics={dyn}", f"seed={trial}", f"planner.seed={trial}"], out / tag)
                    cd.append(m["final"]["cd"])
                    emd.append(m["final"]["emd"])
                    cd0.append(m["initial"]["cd"])
                    emd0.append(m["initial"]["emd"])
                    print(f"{tag}: CD {cd0[-1] * 1e3:.2f} -> {cd[-1] * 1e3:.2f}, EMD {emd0[-1] * 1e3:.2f} -> "
                          f"{emd[-1] * 1e3:.2f} (x1e-3 m)", flush=True)
            rows.append({"hand": hand, "method": method, "n": len(cd), "cd": ci95(cd), "emd": ci95(emd),
                         "initial_cd": ci95(cd0), "initial_emd": ci95(emd0)})
    lines = ["| hand | method | n | CD x1e-3 | EMD x1e-3 | initial CD | initial EMD |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        f = lambda mh: f"{mh[0] * 1e3:.2f} +- {mh[1] * 1e3:.2f}"  # noqa: E731
        lines.append(f"| {r['hand']} | {r['method']} | {r['n']} | {f(r['cd'])} | {f(r['emd'])} | "
                     f"{f(r['initial_cd'])} | {f(r['initial_emd'])} |")
    table = "\n".join(lines)
    print(table)
    from crosshand.core.atomic import write_bytes_atomic

    write_bytes_atomic(out / "table1.json", (json.dumps({"rows": rows, "preset": a.preset,
                                                          "overrides": a.overrides}, indent=1) + "\n").encode())
    write_bytes_atomic(out / "table1.md", (table + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
