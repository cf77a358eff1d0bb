"""Which checkpoint would each selection metric have picked? Re-score a finished run's kept epochs.

A run trained with keep_epoch_checkpoints (bench/acceptance.py --curve) holds every epoch's weights.
For each of them this computes the selection metrics of learn/train/rollout_selection.py on the
run's own validation episodes (the training hands' split, read back from the checkpoint, reduced
to --hand-points hand particles as the bench trained them), reads the one-step validation loss from
metrics.jsonl, and says which epoch each metric picks (the lowest; ties: the earliest, as the
trainer keeps the first best). With the bench's --json of that run (its learning curve on the
held-out hand), the table shows the held-out columns of each picked epoch, so one can see whether a
metric picks checkpoints that are better where it matters.

    .venv/bin/python bench/selection_rescore.py --select rollout10_mse rollout10_chamfer --hand-points 64 \\
        --run runs/acceptance/work/push/ours__ability+xhand runs/acceptance/results.json "ours" \\
        --out runs/acceptance/selection.md --json runs/acceptance/selection.json

Resumable in effect: scored epochs are cached (by metric and epoch) in <run>/selection_rescore.json,
or with --cache-dir in a file there named after the run folder (runs of others stay untouched).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

COLUMNS = (("one_step_mse", "one-step MSE [m²]"), ("rollout10_mse", "10-step MSE [m²]"),
           ("one_step_chamfer", "one-step Chamfer [m]"), ("rollout10_chamfer", "10-step Chamfer [m]"),
           ("rollout10_emd", "10-step EMD [m]"))


def validation_episodes(run: Path, hand_points: int) -> list:
    """The run's validation episodes as it trained on them (names from its best checkpoint)."""
    from crosshand.core.config import load_config
    from crosshand.learn.checkpoint import read_checkpoint
    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.sweep.reduce import keep_hand_points
    from crosshand.learn.train.config import TrainConfig

    cfg = load_config(TrainConfig, str(run / "config.yaml"))
    names = set(read_checkpoint(run / "checkpoints" / "best.pt")["dataset"]["val_episode_names"])
    paths = [f for s in cfg.data.sources for f in expand_paths(s.path) if str(f) in names]
    if len(paths) != len(names):
        raise SystemExit(f"{run}: found {len(paths)} of its {len(names)} validation episodes under its sources")
    return keep_hand_points([load_episode(f) for f in paths], hand_points), cfg


def score_run(run: Path, metrics: list[str], hand_points: int, cache_path: Path) -> dict:
    """{"epochs": [...], metric: [value per epoch], "val_loss": [...], "seconds": {metric: per epoch}}."""
    import torch

    from crosshand.learn.checkpoint import load_world_model
    from crosshand.learn.train.rollout_selection import parse_rollout_selection, rollout_validation
    from crosshand.learn.train.run_dir import RunPaths

    cache = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    eps, cfg = validation_episodes(run, hand_points)
    kept = RunPaths(run).epoch_checkpoints()
    if not kept:
        raise SystemExit(f"{run}: no kept epoch checkpoints (train with keep_epoch_checkpoints=true)")
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    out = {"epochs": [e for e, _ in kept], "val_episodes": len(eps),
           "val_loss": [next(r["val_loss"] for r in lines if r["epoch"] == e) for e, _ in kept], "seconds": {}}
    for name in metrics:
        sel = parse_rollout_selection(name)
        if sel is None:
            raise SystemExit(f"--select {name!r} is not a rollout metric ([<domain>_]rollout<H>_<mse|chamfer>)")
        vals, secs = [], []
        for epoch, path in kept:
            key = f"{name}/{epoch}"
            if key not in cache:
                t0 = time.process_time()
                v = rollout_validation(load_world_model(path), eps, sel, torch.device("cpu"),
                                       cfg.eval.contact_distance, max(cfg.eval.horizons))[sel.key]
                cache[key] = {"value": v, "cpu_s": time.process_time() - t0}
                cache_path.write_text(json.dumps(cache, indent=1))  # small: rewritten whole after each epoch
            vals.append(cache[key]["value"])
            secs.append(cache[key]["cpu_s"])
        out[name], out["seconds"][name] = vals, secs
    return out


def held_out_curve(bench_json: Path, label: str) -> dict[int, dict]:
    """epoch -> the held-out column means of the bench's learning curve of row `label`."""
    r = json.loads(bench_json.read_text())
    for run in r["runs"].values():
        curve = run["eval"].get("curve", {}).get(label)
        if curve:
            return {p["epoch"]: {k: p["model"][k]["mean"] for k, _ in COLUMNS} for p in curve}
    raise SystemExit(f"{bench_json}: no learning curve of {label!r}")


def markdown(results: list[dict], metrics: list[str]) -> str:
    head = ("| run | picked by | epoch | value | " + " | ".join(c for _, c in COLUMNS) + " |\n"
            + "|---" * (4 + len(COLUMNS)) + "|\n")
    rows = []
    for r in results:
        s, held = r["scores"], r["held_out"]
        for crit in ["val_loss", *metrics, "last epoch"]:
            if crit == "last epoch":
                i, value = len(s["epochs"]) - 1, ""
            else:
                i = min(range(len(s["epochs"])), key=lambda j: (s[crit][j], j))
                value = f"{s[crit][i]:.3g}"
            e = s["epochs"][i]
            cells = [f"{held[e][k]:.2e}" if e in held else "" for k, _ in COLUMNS]
            rows.append(f"| {r['label']} | {crit} | {e} | {value} | " + " | ".join(cells) + " |")
    per_epoch = ["", "| run | epoch | validation loss | " + " | ".join(metrics) + " | held-out 10-step MSE [m²] |",
                 "|---" * (4 + len(metrics)) + "|"]
    for r in results:
        s, held = r["scores"], r["held_out"]
        for i, e in enumerate(s["epochs"]):
            per_epoch.append(f"| {r['label']} | {e} | {s['val_loss'][i]:.4g} | "
                             + " | ".join(f"{s[m][i]:.3g}" for m in metrics)
                             + (f" | {held[e]['rollout10_mse']:.2e} |" if e in held else " | |"))
    return head + "\n".join(rows) + "\n" + "\n".join(per_epoch) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", nargs=3, action="append", required=True, metavar=("RUN_DIR", "BENCH_JSON", "LABEL"),
                   help="a run folder with kept epoch checkpoints, the bench --json holding its learning curve "
                        "('-': none) and its row label there (repeatable)")
    p.add_argument("--select", nargs="+", default=["rollout10_mse", "rollout10_chamfer"])
    p.add_argument("--hand-points", type=int, default=0, help="as the bench trained the run (0: all)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--cache-dir", default=None, help="where the scored epochs are cached (default: in each run folder)")
    p.add_argument("--out", default=None)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    results = []
    for run_dir, bench_json, label in a.run:
        cache = (Path(a.cache_dir) / (Path(run_dir).as_posix().strip("/").replace("/", "__") + ".json")
                 if a.cache_dir else Path(run_dir) / "selection_rescore.json")
        cache.parent.mkdir(parents=True, exist_ok=True)
        scores = score_run(Path(run_dir), a.select, a.hand_points, cache)
        held = {} if bench_json == "-" else held_out_curve(Path(bench_json), label)
        results.append({"run": run_dir, "label": label, "scores": scores, "held_out": held})
        print(f"{label}: {scores['val_episodes']} validation episodes, epochs {scores['epochs']}", flush=True)
    md = markdown(results, a.select)
    print(md)
    if a.out:
        Path(a.out).write_text(md)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
