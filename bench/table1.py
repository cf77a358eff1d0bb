"""The paper's Table I: model-based control of plasticine reshaping on the Ability hand and the XHand.

For each method (a co-trained checkpoint, a human-only checkpoint, and the simulator itself as
the oracle dynamics), each hand and each target letter (X, R, T, A), `--trials` closed-loop runs
of `crosshand plan` (plan/closed_loop.py) from different dough seeds; the final Chamfer distance
and exact EMD to the target, mean +- the 95 % confidence half-width (Student t, n - 1 dof) over
the letters x trials, x 1e-3 (metres, as the paper prints them). Runs are resumable: each trial
writes its own metrics.json under --out and is skipped when it exists; one env (and one oracle
env) is built per hand and reused by all its trials.

The two checkpoints: given (--cotrain, --human), or trained here with --train (the same steps a
user runs, each resumable and skipped once done):
    1. simulated robot-hand data: `crosshand generate --config configs/data/tiny.yaml` (plasticine)
    2. the measured-domain stand-in (human hand, hidden material/effect prior, depth cameras):
       `crosshand generate --config configs/data/real_standin.yaml` on the tiny plasticine scene
    3. `crosshand train --config configs/learn/cotrain.yaml` on both (sim:real 1:1, cotrain_ratio
       1.0) and on the stand-in alone (human only)
at the scale the --sim-* / --real-* / --epochs options set (defaults: minutes on a CPU, far below
the paper's). The planning preset must use the scene the data came from (configs/plan/tiny.yaml:
the tiny scene).

Beside the table it prints the target's own sampling noise: the Chamfer distance between two
farthest-point samplings of the same letter and between different letters at the preset's point
count. A final CD above the first is not a difference in shape the metric can see.

    python bench/table1.py --train --trials 5 --out runs/table1                # everything, tiny scale
    python bench/table1.py --cotrain runs/cotrain/checkpoints/best.pt \\
        --human runs/human/checkpoints/best.pt --trials 5 --out runs/table1
    python bench/table1.py --trials 1 --out runs/table1                        # oracle row only
    python bench/table1.py --pool s0=runs/table1 s1=runs/table1_s1 --out runs/table1_pooled  # two training seeds

--pool reads the finished runs of several --out folders, one per training seed (each with its own
co-train and human-only checkpoints, the same preset and trials), and prints each seed's pairs, the
pairs of all seeds together, and each model's seed-to-seed difference on the same doughs: the seed
noise a gap between the two models has to exceed. The oracle's runs may sit in any of the folders.

Paper (real robots, 20 runs per cell): co-train CD 6.95 +- 0.10 / 6.85 +- 0.13, EMD 4.92 +- 0.13 /
4.78 +- 0.15; human-only CD 7.15 +- 0.12 / 7.22 +- 0.19, EMD 5.23 +- 0.17 / 5.18 +- 0.22 (Ability / XHand).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

LETTERS = ("X", "R", "T", "A")
HANDS = ("ability", "xhand")
ROBOT_HANDS = ("ability", "allegro", "leap", "shadow", "shadow_no_forearm", "xhand")


def ci95(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95 % interval, Student t with n - 1 degrees of freedom); n = 1: nan."""
    from crosshand.core.stats import t_half_width

    v = np.asarray(values, np.float64)
    return float(v.mean()), t_half_width(v)


# ---- the checkpoints ------------------------------------------------------------------------------
def crosshand(args: list[str]) -> None:
    """One `crosshand` CLI call in a child process (what a user types); a failure stops the script."""
    cmd = [sys.executable, "-m", "crosshand.cli", *args]
    print("$ crosshand " + " ".join(args), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)


def train_checkpoints(a: argparse.Namespace) -> tuple[Optional[str], Optional[str]]:
    """Generate the data and train the co-trained and the human-only model (module doc); returns
    their best.pt paths. Each step is skipped when its output exists (generate and train resume)."""
    work = Path(a.work)
    sim, real = work / "data" / "sim", work / "data" / "real"
    common = ["backend=local", "progress=false", "tasks=[plasticine]", f"episode.steps_per_primitive={a.episode_steps}"]
    if "cotrain" in a.train_models:  # the human-only model needs no simulated data
        crosshand(["generate", "--config", "configs/data/tiny.yaml", f"out={sim}", f"hands=[{','.join(a.sim_hands)}]",
                   f"episodes={a.sim_episodes}", f"batch={a.batch}", f"seed={a.data_seed}", *common])
    crosshand(["generate", "--config", "configs/data/real_standin.yaml", f"out={real}",
               f"domain.labels={work / 'data' / 'real_labels'}", f"envs.plasticine.preset={a.real_env}",
               f"episodes={a.real_episodes}", f"batch={a.batch}", f"seed={a.data_seed + 1000}",
               f"domain.observe.count={a.real_points}", *common])
    sim_src = f"{{path: '{sim}/*/plasticine', domain: sim, weight: 1.0}}"
    real_src = f"{{path: '{real}/*/plasticine', domain: real, weight: 1.0}}"
    train = ["device=cpu", "cpu_threads=1", f"optim.epochs={a.epochs}", f"optim.steps_per_epoch={a.steps_per_epoch}",
             f"optim.batch_size={a.batch_size}", f"loss.no_correspondence={a.measured_loss}",
             f"model.hidden={a.hidden}", f"data.resample_points={a.real_points}", f"seed={a.train_seed}",
             f"eval.horizons=[{max(1, a.episode_steps // 4)},{max(1, a.episode_steps // 2)}]", "progress=false",
             *a.train_overrides]
    out = {}
    for name, sources, extra in (("cotrain", f"[{sim_src}, {real_src}]", ["data.cotrain_ratio=1.0"]),
                                 ("human", f"[{real_src}]", ["data.cotrain_ratio=null"])):
        ckpt = work / name / "checkpoints" / "best.pt"
        if name not in a.train_models:
            out[name] = None
            continue
        if not ckpt.is_file() or not (work / name / "done").is_file():
            crosshand(["train", "--config", "configs/learn/cotrain.yaml", f"run_dir={work / name}",
                       f"data.sources={sources}", *extra, *train])
            (work / name / "done").write_text("trained\n")
        out[name] = str(ckpt)
    return out["cotrain"], out["human"]


# ---- the closed-loop trials -----------------------------------------------------------------------
def trial_config(preset: str, overrides: list[str], out: Path):
    from crosshand.core.config import load_config
    from crosshand.plan.closed_loop import PlanRunConfig

    return load_config(PlanRunConfig, preset, [*overrides, f"out={out}", "gif=false"])


def noise_floor(preset: str, overrides: list[str], letters: list[str]) -> dict[str, float]:
    """Chamfer [m] between the target (seed 0) and a second FPS sampling (seed 1) of: the same
    letter (mean over the letters), the other letters, and the same slab unpressed (depth 0: where
    a planner starts). The second sampling has as many points as the env observes (its
    n_object_particles), as the dough a run is scored on. A plan can gain at most about flat - same."""
    import dataclasses

    from crosshand.plan.costs import chamfer_np
    from crosshand.plan.targets import make_target
    from crosshand.sim.envs import load_env_config

    cfg = trial_config(preset, overrides, Path("unused"))
    t = cfg.target
    observed = int(load_env_config(cfg.env, list(cfg.env_overrides)).n_object_particles)

    def pts(letter: str, seed: int, n: int, depth: Optional[float] = None) -> np.ndarray:
        return make_target(dataclasses.replace(t, letter=letter, seed=seed, n_points=n,
                                               depth=t.depth if depth is None else depth)).points

    target = {x: pts(x, 0, t.n_points) for x in letters}
    same = [chamfer_np(pts(x, 1, observed), target[x]) for x in letters]
    other = [chamfer_np(pts(y, 1, observed), target[x]) for x in letters for y in letters if y != x]
    flat = [chamfer_np(pts(x, 1, observed, depth=0.0), target[x]) for x in letters]
    return {"same_letter_resampled": float(np.mean(same)), "other_letters": float(np.mean(other)) if other else
            float("nan"), "flat_slab": float(np.mean(flat)), "n_points": int(t.n_points), "observed_points": observed}


def paired_difference(trials: dict[tuple[str, str], dict[tuple[str, int], dict]], first: str, second: str,
                      hand: str | tuple[str, ...], key: str = "cd") -> Optional[dict]:
    """`first` minus `second` trial by trial: the final `key` of the two methods' runs of the same hand,
    letter and trial seed (the same dough and planner seed), mean +- 95 % half-width over the pairs, and
    how many pairs the first is lower in. `hand` is one hand, or a tuple of hands pooled (its label joins
    them with '+'). Only the runs both methods have are paired (the oracle row's trial 0 against a
    model's 5 trials: 4 pairs a hand). None when no (hand, letter, trial) ran with both."""
    hands = (hand,) if isinstance(hand, str) else tuple(hand)
    a = {(h, *k): m for h in hands for k, m in trials.get((first, h), {}).items()}
    b = {(h, *k): m for h in hands for k, m in trials.get((second, h), {}).items()}
    both = sorted(set(a) & set(b))
    if not both:
        return None
    d = [a[k]["final"][key] - b[k]["final"][key] for k in both]
    mean, half = ci95(d)
    return {"hand": "+".join(hands), "first": first, "second": second, "key": key, "n": len(d), "mean": mean,
            "half": half, "first_lower": int(sum(x < 0 for x in d))}


def all_pairs(trials: dict[tuple[str, str], dict[tuple[str, int], dict]], hands: list[str]) -> list[dict]:
    """The paired differences the table is read by: co-train minus human only per hand and both hands
    pooled, then each model minus the oracle per hand (on the oracle's trials), for CD and EMD; the
    pairs whose methods did not both run are left out."""
    pooled = [tuple(hands)] if len(hands) > 1 else []
    wanted = [("co-train", "human only", h) for h in [*hands, *pooled]]
    wanted += [(model, "simulator oracle", h) for model in ("co-train", "human only") for h in hands]
    return [p for first, second, h in wanted for key in ("cd", "emd")
            if (p := paired_difference(trials, first, second, h, key)) is not None]


# ---- several training seeds ---------------------------------------------------------------------
METHODS = ("co-train", "human only", "simulator oracle")
ORACLE = "simulator oracle"


def parse_pool(specs: list[str]) -> list[tuple[str, Path]]:
    """--pool's LABEL=DIR items (a bare DIR is labelled by its folder name): one --out of this script per
    training seed, each holding that seed's co-train and human-only runs. Labels must differ."""
    out = []
    for spec in specs:
        label, sep, path = spec.partition("=")
        if not sep:
            label, path = Path(spec).name, spec
        if not label or not path:
            raise ValueError(f"--pool {spec!r}: expected LABEL=DIR or DIR")
        if not Path(path).is_dir():
            raise FileNotFoundError(f"--pool {spec!r}: no folder {path}")
        out.append((label, Path(path)))
    labels = [lab for lab, _ in out]
    if len(set(labels)) != len(labels):
        raise ValueError(f"--pool labels repeat: {labels} (give LABEL=DIR)")
    if len(out) < 2:
        raise ValueError("--pool needs two or more folders (one per training seed)")
    return out


def run_tag(method: str, hand: str, letter: str, trial) -> str:
    """A run's folder under --out (run_trials writes it, collect_runs reads it): <method with _ for
    spaces>/<hand>/<letter>/<trial>."""
    return f"{method.replace(' ', '_')}/{hand}/{letter}/{trial}"


def collect_runs(out: Path, hands: list[str], letters: list[str], trials: Optional[int] = None,
                 oracle_trials: Optional[int] = None) -> dict[tuple[str, str], dict[tuple[str, int], dict]]:
    """The finished runs under one --out, as run_trials keys them: (method, hand) -> (letter, trial) ->
    metrics; a trial folder is run_tag(...)/metrics.json. Only
    trials below `trials` (the oracle's: `oracle_trials`, default `trials`; None: all) are read, so seeds
    that got different numbers of trials can be compared on the same ones."""
    runs: dict[tuple[str, str], dict[tuple[str, int], dict]] = {}
    for method in METHODS:
        limit = (oracle_trials if oracle_trials is not None else trials) if method == ORACLE else trials
        for hand in hands:
            for letter in letters:
                for f in sorted(out.glob(f"{run_tag(method, hand, letter, '*')}/metrics.json")):
                    if f.parent.name.isdigit() and (limit is None or int(f.parent.name) < limit):
                        runs.setdefault((method, hand), {})[(letter, int(f.parent.name))] = json.loads(f.read_text())
    return runs


def shared_oracle(by_seed: dict[str, dict]) -> dict[tuple[str, str], dict[tuple[str, int], dict]]:
    """The oracle's runs of all folders, each (hand, letter, trial) once: the oracle does not depend on a
    training seed, so folders may hold copies of the same runs; copies that differ are an error (two
    oracle configurations mixed)."""
    union: dict[tuple[str, str], dict[tuple[str, int], dict]] = {}
    for label, trials in by_seed.items():
        for (method, hand), runs in trials.items():
            if method != ORACLE:
                continue
            for key, m in runs.items():
                seen = union.setdefault((method, hand), {}).get(key)
                if seen is not None and (seen["final"] != m["final"] or seen["initial"] != m["initial"]):
                    raise ValueError(f"the oracle's run {hand} {key} differs between the pooled folders ({label})")
                union[(method, hand)][key] = m
    return union


def gap_runs(trials: dict, hand: str, key: str) -> dict[tuple[str, int], dict]:
    """co-train minus human only of each (letter, trial) both ran on `hand`, as a run's "final" value."""
    a, b = trials.get(("co-train", hand), {}), trials.get(("human only", hand), {})
    return {k: {"final": {key: a[k]["final"][key] - b[k]["final"][key]}} for k in sorted(set(a) & set(b))}


def pool_seeds(by_seed: dict[str, dict], hands: list[str]) -> dict:
    """The table's pairs over several training seeds (by_seed: label -> collect_runs of its folder).
    per_seed: all_pairs of each seed, its models against every oracle run. pooled: the same with the pairs
    of all seeds together, keyed (seed, hand, letter, trial); an oracle run pairs with each seed's model
    run of its key, so in the model-minus-oracle rows it counts once per seed. seed_to_seed: each model
    of every later seed minus itself at the first seed, paired by (hand, letter, trial) (the same dough
    and planner seed: what the training seed alone changes), and the gap co-train minus human only of a
    later seed minus the first's. rows: the summary rows of the models over all seeds, the oracle once."""
    labels = list(by_seed)
    oracle = shared_oracle(by_seed)
    own = {lab: {**{k: v for k, v in t.items() if k[0] != ORACLE}, **oracle} for lab, t in by_seed.items()}
    combined: dict[tuple[str, str], dict[tuple, dict]] = {}
    for lab, trials in own.items():
        for mh, runs in trials.items():
            for (letter, trial), m in runs.items():
                combined.setdefault(mh, {})[(lab, letter, trial)] = m
    pooled_hands = [*hands, tuple(hands)] if len(hands) > 1 else list(hands)
    seed_to_seed = []
    first = labels[0]
    for lab in labels[1:]:
        for model in ("co-train", "human only"):
            pair = {(f"{model} {s}", h): own[s].get((model, h), {}) for s in (lab, first) for h in hands}
            seed_to_seed += [p for h in pooled_hands for key in ("cd", "emd")
                             if (p := paired_difference(pair, f"{model} {lab}", f"{model} {first}", h, key))]
        for key in ("cd", "emd"):
            gaps = {(f"gap {s}", h): gap_runs(own[s], h, key) for s in (lab, first) for h in hands}
            seed_to_seed += [{**p, "key": key} for h in pooled_hands
                             if (p := paired_difference(gaps, f"gap {lab}", f"gap {first}", h, key))]
    rows = [summary_row(f"{method} ({'+'.join(labels)})" if method != ORACLE else method, hand,
                        list(combined[(method, hand)].values()) if method != ORACLE else list(oracle[(method, hand)].values()))
            for method in METHODS for hand in hands
            if (combined if method != ORACLE else oracle).get((method, hand))]
    return {"seeds": labels, "per_seed": {lab: all_pairs(own[lab], hands) for lab in labels},
            "pooled": all_pairs(combined, hands), "seed_to_seed": seed_to_seed, "rows": rows}


def pooled_markdown(pool: dict) -> str:
    """pool_seeds' result as the table of the pooled rows and the paired lines, seed by seed."""
    parts = [table_markdown(pool["rows"])]
    for lab, pairs in pool["per_seed"].items():
        parts.append(f"seed {lab}:\n" + "\n".join(paired_markdown(p) for p in pairs))
    parts.append(f"pooled over {'+'.join(pool['seeds'])}:\n" + "\n".join(paired_markdown(p) for p in pool["pooled"]))
    parts.append("seed to seed (same hand, letter, trial):\n" + "\n".join(paired_markdown(p) for p in pool["seed_to_seed"]))
    return "\n\n".join(parts)


def run_order(methods: list[tuple[str, str]], letters: list[str], trials: int, oracle_trials: Optional[int],
              order: str = "method") -> list[tuple[str, str, str, int]]:
    """(method, source, letter, trial) of one hand's runs in the order they run. "method": each method's
    letters x trials in turn (as before); "trial": trial 0 of every letter and method, then trial 1, ...,
    so a run stopped part way leaves every method with the same (letter, trial) runs, the pairs the
    paired differences are made of. The oracle runs `oracle_trials` per letter (None: `trials`)."""
    if order not in ("method", "trial"):
        raise ValueError(f"run order {order!r}: expected 'method' or 'trial'")
    runs = [(method, source, letter, trial)
            for method, source in methods for letter in letters
            for trial in range(oracle_trials if source == "simulator" and oracle_trials is not None else trials)]
    if order == "trial":  # stable: within a trial, letters in their order, methods in theirs
        runs.sort(key=lambda r: (r[3], letters.index(r[2])))
    return runs


def run_trials(a: argparse.Namespace, methods: list[tuple[str, str]]) -> tuple[list[dict], dict]:
    from crosshand.plan.closed_loop import build_env, run
    from crosshand.plan.dynamics import SimulatorDynamics, WorldModelDynamics
    from crosshand.sim import backend

    backend.init("cpu")
    out = Path(a.out)
    results: dict[tuple[str, str], dict[tuple[str, int], dict]] = {}  # (method, hand) -> (letter, trial) -> metrics
    for hand in a.hands:
        env: Optional[Any] = None
        dyn: dict[str, Any] = {}
        try:
            for method, source, letter, trial in run_order(methods, a.letters, a.trials, a.oracle_trials, a.order):
                extra = a.oracle_overrides if source == "simulator" else []
                tag = run_tag(method, hand, letter, trial)
                done = out / tag / "metrics.json"
                if done.is_file():
                    m = json.loads(done.read_text())
                elif a.collect_only:
                    continue
                else:
                    cfg = trial_config(a.preset, [*a.overrides, *extra, f"hand={hand}", f"target.letter={letter}",
                                                  f"dynamics={source}", f"seed={trial}",
                                                  f"planner.seed={trial}"], out / tag)
                    env = env if env is not None else build_env(cfg)
                    if method not in dyn:
                        dyn[method] = (SimulatorDynamics(build_env(cfg, cfg.sim_batch)) if source == "simulator"
                                       else WorldModelDynamics.from_checkpoint(source, cfg.device,
                                                                               chunk=cfg.planner.samples,
                                                                               hand_points=cfg.hand_points))
                    t0, c0 = time.perf_counter(), time.process_time()
                    m = run(cfg, progress=False, dynamics=dyn[method], env=env)
                    # wall and this process's CPU (user + sys): on a shared machine only the second is the run's cost
                    m["seconds"], m["cpu_seconds"] = time.perf_counter() - t0, time.process_time() - c0
                results.setdefault((method, hand), {})[(letter, trial)] = m
                lags = [s["hand_lag"]["wrist_m"] for s in m["steps"] if s.get("hand_lag")]
                print(f"{tag}: CD {m['initial']['cd'] * 1e3:.2f} -> {m['final']['cd'] * 1e3:.2f}, EMD "
                      f"{m['initial']['emd'] * 1e3:.2f} -> {m['final']['emd'] * 1e3:.2f} (x1e-3 m)"
                      # a hand far behind its targets when observed: the scene was not at rest
                      + (f", wrist lag up to {max(lags) * 1e3:.1f} mm" if lags else "")
                      + (f", {m['seconds']:.0f} s" if "seconds" in m else "")
                      + (f" ({m['cpu_seconds']:.0f} s CPU)" if "cpu_seconds" in m else ""), flush=True)
        finally:
            for d in dyn.values():
                if isinstance(d, SimulatorDynamics):
                    d.env.close()
            if env is not None:
                env.close()
    rows = [summary_row(method, hand, list(results[(method, hand)].values()))
            for method, _ in methods for hand in a.hands if results.get((method, hand))]
    return rows, results


def summary_row(method: str, hand: str, ms: list[dict]) -> dict:
    """One row of the table from the runs' metrics: final and initial CD / EMD, and final - initial
    run by run (each run's own start: the observed particles are an FPS subset drawn by the seed),
    each as (mean, 95 % half-width); how many replans held of how many."""
    def stat(get) -> tuple[float, float]:
        return ci95([get(m) for m in ms])

    # the wrist's lag behind its targets when each run ended (metrics.json's hand_lag of the last step;
    # None for runs recorded before it): with settle steps the final dough is scored with the hand at rest
    lags = [m["steps"][-1]["hand_lag"]["wrist_m"] for m in ms if m["steps"] and m["steps"][-1].get("hand_lag")]
    return {"hand": hand, "method": method, "n": len(ms), "wrist_lag_end_max": max(lags) if lags else None,
            "cd": stat(lambda m: m["final"]["cd"]), "emd": stat(lambda m: m["final"]["emd"]),
            "initial_cd": stat(lambda m: m["initial"]["cd"]), "initial_emd": stat(lambda m: m["initial"]["emd"]),
            "cd_change": stat(lambda m: m["final"]["cd"] - m["initial"]["cd"]),
            "emd_change": stat(lambda m: m["final"]["emd"] - m["initial"]["emd"]),
            "held": sum(bool(s.get("held")) for m in ms for s in m["steps"][1:]),
            "replans": sum(len(m["steps"]) - 1 for m in ms)}


def table_markdown(rows: list[dict]) -> str:
    lines = ["| hand | method | n | CD x1e-3 | EMD x1e-3 | initial CD | initial EMD | CD - initial | EMD - initial "
             "| held | wrist lag at the end (max) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda mh, sign="": f"{mh[0] * 1e3:{sign}.2f} +- {mh[1] * 1e3:.2f}"  # noqa: E731
    for r in rows:
        lag = r.get("wrist_lag_end_max")
        # the changes signed: a plan that made the dough worse reads +, one that helped -
        lines.append(f"| {r['hand']} | {r['method']} | {r['n']} | {f(r['cd'])} | {f(r['emd'])} | "
                     f"{f(r['initial_cd'])} | {f(r['initial_emd'])} | {f(r['cd_change'], '+')} | "
                     f"{f(r['emd_change'], '+')} | "
                     f"{r['held']} of {r['replans']} | {'n/a' if lag is None else f'{lag * 1e3:.1f} mm'} |")
    return "\n".join(lines)


def paired_markdown(p: dict) -> str:
    return (f"{p['hand']}: {p['first']} minus {p['second']}, final {p['key'].upper()} per trial: "
            f"{p['mean'] * 1e3:+.3f} +- {p['half'] * 1e3:.3f} x1e-3 m (n = {p['n']} pairs, "
            f"{p['first']} lower in {p['first_lower']})")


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
    ap.add_argument("--collect-only", action="store_true",
                    help="tabulate the trials already under --out, run none (n says how many each row has)")
    ap.add_argument("--oracle-trials", type=int, help="trials per letter of the oracle row (default: --trials)")
    ap.add_argument("--order", choices=["method", "trial"], default="method",
                    help="method: each method's runs in turn; trial: trial 0 of every letter and method first, "
                         "then trial 1, ... (a run stopped part way leaves the methods' pairs complete)")
    ap.add_argument("--oracle-overrides", nargs="*", default=[],
                    help="dotted overrides for the oracle's trials only (its search budget: one candidate is a simulation)")
    ap.add_argument("--pool", nargs="+", metavar="LABEL=DIR",
                    help="run nothing: pool the finished runs of several --out folders, one per training seed "
                         "(per seed, pooled, and seed-to-seed pairs; the table of all seeds' runs) into --out; "
                         "only trials below --trials (the oracle's: --oracle-trials) are read")
    t = ap.add_argument_group("training the two checkpoints (--train)")
    t.add_argument("--train", action="store_true", help="generate data and train the checkpoints not given")
    t.add_argument("--work", help="data and training runs (default: <out>/train)")
    t.add_argument("--sim-hands", nargs="+", default=list(ROBOT_HANDS), help="simulated hands of the co-training data")
    t.add_argument("--sim-episodes", type=int, default=2, help="simulated episodes per hand")
    t.add_argument("--real-episodes", type=int, default=12, help="measured-domain stand-in (human hand) episodes")
    t.add_argument("--real-env", default="configs/envs/plasticine_tiny.yaml", help="the stand-in's scene")
    t.add_argument("--real-points", type=int, default=300, help="camera points per stand-in frame (and resampled per window)")
    t.add_argument("--episode-steps", type=int, default=10, help="control steps of each episode's one primitive")
    t.add_argument("--batch", type=int, default=2, help="scenes simulated together while generating")
    t.add_argument("--data-seed", type=int, default=0)
    t.add_argument("--epochs", type=int, default=3)
    t.add_argument("--steps-per-epoch", type=int, default=10)
    t.add_argument("--batch-size", type=int, default=8)
    t.add_argument("--hidden", type=int, default=32)
    t.add_argument("--measured-loss", default="chamfer", choices=["chamfer", "sinkhorn"],
                   help="loss on the stand-in's frames (no correspondence); the preset's sinkhorn took ~100 s per "
                        "32-scene step on this loaded 2-core CPU (learn/losses.py sinkhorn_plan)")
    t.add_argument("--train-seed", type=int, default=0)
    t.add_argument("--train-models", nargs="+", default=["cotrain", "human"], choices=["cotrain", "human"],
                   help="which of the two to train (the others: --cotrain / --human or left out)")
    t.add_argument("--train-only", action="store_true", help="stop after training (no trials)")
    t.add_argument("--train-overrides", nargs="*", default=[], help="more dotted overrides for both trainings")
    ap.add_argument("overrides", nargs="*", help="dotted overrides of the preset for every trial")
    a = ap.parse_args(argv)
    a.work = a.work or str(Path(a.out) / "train")

    if a.pool:
        return pool_main(a)
    t0 = time.perf_counter()
    if a.train and not (a.cotrain and a.human):
        cotrain, human = train_checkpoints(a)
        a.cotrain, a.human = a.cotrain or cotrain, a.human or human
    trained_s = time.perf_counter() - t0
    if a.train_only:
        print(f"checkpoints: co-train {a.cotrain}, human only {a.human} ({trained_s:.0f} s)")
        return 0
    methods = [(n, p) for n, p in (("co-train", a.cotrain), ("human only", a.human)) if p]
    if not a.no_oracle:
        methods.append(("simulator oracle", "simulator"))
    if not methods:
        print("nothing to run: give --cotrain / --human checkpoints, --train, or leave the oracle on", file=sys.stderr)
        return 1
    rows, trials = run_trials(a, methods)
    floor = noise_floor(a.preset, a.overrides, a.letters)
    table = table_markdown(rows)
    note = (f"target sampling noise ({floor['n_points']} target points, {floor['observed_points']} observed): CD "
            f"between the target and another sampling of the same letter "
            f"{floor['same_letter_resampled'] * 1e3:.2f}e-3 m, between different letters "
            f"{floor['other_letters'] * 1e3:.2f}e-3 m, letter against the unpressed slab "
            f"{floor['flat_slab'] * 1e3:.2f}e-3 m")
    pairs = all_pairs(trials, a.hands)
    paired = "\n".join(paired_markdown(p) for p in pairs)
    print(table)
    print(note)
    if paired:
        print(paired)
    print(f"training {trained_s:.0f} s, all {time.perf_counter() - t0:.0f} s")
    from crosshand.core.atomic import write_bytes_atomic

    out = Path(a.out)
    write_bytes_atomic(out / "table1.json", (json.dumps({"rows": rows, "preset": a.preset, "overrides": a.overrides,
                                                          "oracle_overrides": a.oracle_overrides,
                                                          "checkpoints": {"co-train": a.cotrain, "human only": a.human},
                                                          "noise_floor": floor, "paired": pairs,
                                                          "trials": [{"method": mt, "hand": h, "letter": lt,
                                                                      "trial": k, "initial": m["initial"],
                                                                      "final": m["final"]}
                                                                     for (mt, h), runs in trials.items()
                                                                     for (lt, k), m in sorted(runs.items())]},
                                                         indent=1) + "\n").encode())
    write_bytes_atomic(out / "table1.md", (table + "\n\n" + note + "\n" + (f"\n{paired}\n" if paired else "")).encode())
    return 0


def pool_main(a: argparse.Namespace) -> int:
    """--pool: the pooled table and pairs of several seeds' folders, printed and written to --out."""
    from crosshand.core.atomic import write_bytes_atomic

    try:
        folders = parse_pool(a.pool)
    except (ValueError, FileNotFoundError) as e:
        print(e, file=sys.stderr)
        return 2
    by_seed = {lab: collect_runs(d, a.hands, a.letters, a.trials, a.oracle_trials) for lab, d in folders}
    pool = pool_seeds(by_seed, a.hands)
    text = pooled_markdown(pool)
    print(text)
    out = Path(a.out)
    write_bytes_atomic(out / "table1_pooled.json", (json.dumps({**pool, "folders": {lab: str(d) for lab, d in folders}},
                                                                 indent=1) + "\n").encode())
    write_bytes_atomic(out / "table1_pooled.md", (text + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
