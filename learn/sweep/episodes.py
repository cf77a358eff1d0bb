"""Per-episode values of finished sweep trials, for paired comparisons (learn/sweep/paired.py).

run_trial stores them in each result ("episode_values"); results written before it did hold only the
means over episodes. `backfill` re-runs the sweep's own evaluation (trials.evaluate_trial: the same
held-out split, hand points, measured-cloud points, horizons and first frame) on each such result's
checkpoint and adds the values, after checking that their means reproduce the stored means: a mismatch
means the data, the checkpoint or the evaluation changed since the trial ran, and the result is left
alone (its values would not belong to its table row).

    python -m crosshand.learn.sweep.episodes runs/reproduce_cpu/fig4
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

# the network runs in float32: re-evaluated with another torch thread count (another reduction order) a
# prediction moves by ~1e-7 relative, which a 25-step rollout may grow; 1e-6 of the mean allows that and
# is far below what a change of data or weights does to a mean (session 14's seeds differ by ~3e-2)
MEAN_RTOL = 1e-6


def has_episode_values(result: dict) -> bool:
    return bool(result.get("episode_values", {}).get("episodes"))


def check_against_means(result: dict, values: dict, rtol: float = MEAN_RTOL) -> list[str]:
    """The metrics whose per-episode mean (finite values) differs from the result's stored mean, for the
    model and every baseline; [] when all agree."""
    import numpy as np

    bad = []
    stored = {"model": result["metrics"], **result.get("baselines", {})}
    for pred, metrics in stored.items():
        for m, st in metrics.items():
            mean = st.get("mean", float("nan"))
            vals = [v for v in values.get(pred, {}).get(m, []) if v is not None and math.isfinite(v)]
            if not vals and not math.isfinite(mean):
                continue
            if not vals or not math.isfinite(mean) or not math.isclose(float(np.mean(vals)), mean, rel_tol=rtol, abs_tol=0.0):
                bad.append(f"{pred}.{m}")
    return bad


def backfill(out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Add episode_values to every result of the sweep in out_dir that lacks them (written atomically,
    one result at a time, so a stopped backfill resumes). {"added": [ids], "had": n, "mismatch": {id: [metrics]}}."""
    from crosshand.core.config import decode_config
    from crosshand.learn.sweep.config import SweepConfig
    from crosshand.learn.sweep.trials import (check_same_sweep, episode_values, evaluate_trial, load_sweep_config,
                                              trial_train_config, write_json_atomic)
    from crosshand.learn.train.config import TrainConfig

    out = Path(out_dir)
    if not (out / "sweep.yaml").is_file():
        raise FileNotFoundError(f"{out}/sweep.yaml not found: not a sweep folder (crosshand sweep writes it)")
    cfg: SweepConfig = load_sweep_config(str(out / "sweep.yaml"))
    check_same_sweep(cfg)  # an edited base preset would re-evaluate with another split or model config
    files = sorted((out / "results").glob("*.json"))
    todo = [f for f in files if not has_episode_values(json.loads(f.read_text()))]
    report: dict[str, Any] = {"added": [], "had": len(files) - len(todo), "mismatch": {}}
    bar = None
    if progress and todo:
        from crosshand.core.progress import progress_bar

        bar = progress_bar()
        bar.start()
        task = bar.add_task("per-episode values", total=len(todo))
    try:
        for f in todo:
            r = json.loads(f.read_text())
            trial = r["trial"]
            if not Path(r.get("checkpoint", "")).is_file():
                report["mismatch"][trial["id"]] = [f"checkpoint {r.get('checkpoint')!r} not found"]
                continue
            tc = decode_config(TrainConfig, trial_train_config(cfg, trial), f"trial {trial['id']}")
            ev, held_out, first = evaluate_trial(cfg, tc, trial, r["checkpoint"])
            vals = episode_values(ev)
            bad = check_against_means(r, vals)
            if r.get("eval_episodes") and r["eval_episodes"] != vals["episodes"]:
                bad.append("eval_episodes")
            if r.get("eval_first_frame", first) != first:
                bad.append("eval_first_frame")
            if bad:
                report["mismatch"][trial["id"]] = bad
            else:
                r["episode_values"] = vals
                write_json_atomic(f, r)
                report["added"].append(trial["id"])
            if bar is not None:
                bar.update(task, advance=1, description=f"per-episode values {trial['id']}")
    finally:
        if bar is not None:
            bar.stop()
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir", help="a sweep folder (holds sweep.yaml and results/)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the CPU sweeps train and score with 1)")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    rep = backfill(args.out_dir)
    print(f"{len(rep['added'])} results given per-episode values, {rep['had']} had them, "
          f"{len(rep['mismatch'])} left alone")
    for tid, why in rep["mismatch"].items():
        print(f"  {tid}: means not reproduced ({', '.join(why)})", file=sys.stderr)
    return 1 if rep["mismatch"] else 0


if __name__ == "__main__":
    sys.exit(main())
