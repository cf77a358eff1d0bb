"""Re-derive a stored benchmark row's bias correction under the current rule, from its stored refits.

Why (session 14): the bootstrap's rule changed (the shift is subtracted only where the refits
resolve it; a refit that refused every step is dropped; "at a bound" is the fit's own interval
reaching it, not 1% of the range: diagnose.bootstrap, stats.at_bound). What a row reports from
the correction (its all-episode parameters and interval, the recovery, the truth-in-interval
figures) is a function of what the row stored: the uncorrected estimate and interval, the
jackknife s.e., the refits. So such a row is rescored, not rerun, as long as its decisions would
not change under the new bound rule (check that first: docs/benchmarks.md says how it was checked
for the rows of session 13). The refits' loss histories were not stored before session 14: a
refit that returned the estimate exactly is the one that refused every step (gauss_newton keeps
its start unless a step lowers the loss).

    python -m crosshand.diagnose.benchmark.rescore OUT [--model CONFIG] [--figures]
rewrites OUT/results.json (atomically), marking every changed row with `rescored` (the commit and
what was re-derived); rows already made under the rule are left as they are. `--figures` then
prints the figures of the rows (a partial run's too: it has no figures.json).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.diagnose import library as lib
from crosshand.diagnose.bootstrap import METHOD, BootstrapConfig, from_refits


def rescore_row(row: dict[str, Any], model, cfg: BootstrapConfig | None = None, commit: str = "unknown") -> bool:
    """Rescore `row` in place (module doc); True where it changed. A row without a bias-corrected
    all-episode estimate, or one made under the current rule (its record has boot_theta_all), is
    left alone."""
    cfg = cfg or BootstrapConfig()
    a = row.get("all_episodes")
    bc = (a or {}).get("bias_correction") or {}
    if row.get("error") or "theta_uncorrected" not in bc or "boot_theta_all" in bc:
        return False
    cands = {c.name: c for c in lib.library(model)}
    base = lib.base_parameters(model)
    params = list(base.params) + [p for name in row["accepted"] for p in cands[name].params]
    theta_hat = np.asarray(bc["theta_uncorrected"], float)
    if len(params) != len(theta_hat):
        raise ValueError(f"{row['label']['name']}: {len(theta_hat)} stored parameters, the model's base and accepted "
                         f"effects have {len(params)}")
    lo, hi = np.array([p.lo for p in params]), np.array([p.hi for p in params])
    boot = np.asarray(bc["boot_theta"], float)
    refused = [(i, f"refit {i} returned the estimate exactly: every step refused (the stored row has no loss history)")
               for i, b in enumerate(boot) if np.array_equal(b, theta_hat)]
    interval = tuple(np.asarray(x, float) for x in bc["interval_uncorrected"])
    theta, iv, rec = from_refits(theta_hat, interval, np.asarray(a["se"], float), len(a["episodes"]), boot, lo, hi,
                                 cfg, refused)
    new_bc = {k: v for k, v in bc.items() if k not in ("bias", "spread", "se", "quantile", "fixed_at_bound", "boot_theta")}
    new_bc.update({"method": METHOD, **rec})
    if "theta_uncorrected" not in rec:            # too few refits left: reported as fitted
        new_bc.pop("theta_uncorrected", None)
        new_bc.pop("interval_uncorrected", None)
        new_bc["uncorrected_before_rescore"] = {"theta": theta_hat.tolist(), "interval": [x.tolist() for x in interval]}
    a.update({"theta": np.asarray(theta).tolist(), "interval": [np.asarray(iv[0]).tolist(), np.asarray(iv[1]).tolist()],
              "bias_correction": new_bc,
              "base": {p.name: float(np.exp(t) if p.log else t) for p, t in zip(base.params, theta[:base.k])}})
    if row.get("recovery") is not None:
        # _score_one's figure: the first accepted effect's parameters against the truth, relative to off
        name = row["accepted"][0]
        c = cands[name]
        truth = np.ravel(np.asarray(row["label"]["values"][name], float))
        fitted = np.asarray(theta, float)[base.k:base.k + c.k]
        row["recovery"] = float(np.linalg.norm(fitted - truth) / max(np.linalg.norm(truth - c.off), 1e-12))
    row["rescored"] = {"commit": commit, "what": "the bias correction re-derived from the row's stored refits "
                       "(diagnose.benchmark.rescore): significance rule, refused refits dropped, the bound rule; "
                       "the decisions and every other figure are the row's own"}
    return True


def main(argv: list[str] | None = None) -> int:
    from crosshand.diagnose.benchmark.run import source_commit
    from crosshand.diagnose.model import load_model
    from crosshand.diagnose.session import write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path, help="a benchmark folder (its results.json)")
    ap.add_argument("--model", default=None, help="the diagnosis model config (default: the benchmark's)")
    ap.add_argument("--figures", action="store_true",
                    help="then print the figures of the stored rows (run.score; a partial run's too), one name=value a line")
    args = ap.parse_args(argv)
    path = args.out / "results.json"
    if not path.is_file():
        raise SystemExit(f"rescore: no {path}")
    rows = json.loads(path.read_text())
    model = load_model(args.model or Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml")
    commit = source_commit()
    changed = [name for name, r in rows.items() if rescore_row(r, model, commit=commit)]
    write_json(path, rows)          # atomic, as the benchmark writes it
    print(f"rescored {len(changed)} of {len(rows)} rows: {', '.join(changed) or 'none'}")
    if args.figures:
        for line in figure_lines(list(rows.values())):
            print(line)
    return 0


def figure_lines(rows: list[dict[str, Any]]) -> list[str]:
    """DIAGNOSE.md's figures over stored rows (run.score), with how many rows and the commits they
    ran at: what a benchmark stopped before its end (no figures.json) has measured so far."""
    import collections

    from crosshand.diagnose.benchmark.run import score

    figs = score(rows)
    costs = [r["cost_s"] for r in rows if r.get("cost_s") is not None]
    figs["cost_seconds_per_dataset_median"] = (f"{np.median(costs):.0f} ({min(costs):.0f}-{max(costs):.0f}; "
                                               f"the diagnosis's wall time)" if costs else "n/a")
    figs["rows"] = str(len(rows))
    figs["commits"] = dict(collections.Counter((r.get("commit") or "?")[:7] for r in rows))
    return [f"{k}={v}" for k, v in figs.items()]


if __name__ == "__main__":
    raise SystemExit(main())
