"""Reproduce the paper's Fig. 2, Fig. 4 and Table I on our own simulator's data, and the scaling curve
continued with procedural hands, at a chosen scale, and write the sections of docs/results.md.

    python bench/reproduce.py --scale small --out runs/reproduce                 # every figure, small scale
    python bench/reproduce.py --scale paper --only fig2 --ray-address auto      # one figure on a cluster
    python bench/reproduce.py --scale small --results docs/results.md           # and rewrite those sections
    python bench/reproduce.py --scale cpu --out runs/reproduce_cpu --only fig2 fig4 --results docs/results.md
    python bench/reproduce.py --scale cpu --out runs/reproduce_cpu --only procedural --dry-run   # its commands

Each figure is the project's own commands, run in order and resumable (each skips what is done):
    data    `crosshand generate` (configs/data/paper.yaml: simulated robot hands, plasticine and push;
            configs/data/real_standin.yaml: the measured-domain stand-in, human hand) at the scale's size
    fig2    `crosshand sweep --config configs/sweeps/embodiment_scaling.yaml`: every target hand, every
            subset of the other hands, target-only and all hands
    fig4    `crosshand sweep --config configs/sweeps/cotrain_ratio.yaml`: ratios 0 ... 4 and sim-only,
            evaluated on held-out measured episodes
    table1  `bench/table1.py` with the fig4 sweep's ratio-1 (co-trained) and ratio-0 (measured only)
            checkpoints, plus the simulator-oracle row
    procedural  beyond the paper: `crosshand generate` of the scale's procedural hands (procedural/<seed>)
            into <out>/data/procedural, every hand linked into <out>/data/sim_procedural (not into
            data/sim, whose sim/*/{task} glob is Fig. 4's simulated source), then `crosshand sweep
            --config configs/sweeps/embodiment_scaling.yaml` with Fig. 2's recipe at the scale and the
            sampled subsets (train_pool, subset_sizes): the targets scored on their own held-out episodes,
            trained on subsets of the other robot hands and the procedural ones (at `cpu` the settings of
            configs/sweeps/procedural_scaling.yaml, docs/results.md "Beyond the paper")
A scale is a set of dotted overrides (SCALES below; `--set key=value` adds more). `toy` runs the
sweeps on the synthetic pushing episodes of crosshand.learn.data.synthetic in seconds: it checks
the driving, not physics, and its section says so. `cpu` is the largest that fits a 2-core CPU in
about an hour (data 9 min, Fig. 2 37 min, Fig. 4 13 min at load 5-10), with the world-model acceptance's reduced recipe (docs/results.md, fifth
round: plasticine on settled dough, 64 hand particles, batch 8, one torch thread, frames from t = 3),
where that recipe beats all three baselines on a held-out hand; push does not yet, so it is not run.
A scale may name a data folder to reuse (`reuse_sim`): its hands are linked into <out>/data/sim, the
hands it lacks are generated with its own generate_config.yaml (so every hand has the same scenes).

docs/results.md: each figure's section lies between `<!-- reproduce:<name> -->` and
`<!-- /reproduce:<name> -->`; a run replaces its own sections and leaves the rest of the file
alone. A section states the scale, the seeds, the commands, the time and the table.
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

FIGURES = ("fig2", "fig4", "table1", "procedural")
# procedural hands left out of every pool: procedural/4 and /15 (one finger and a thumb) left the dough
# still in 14 of 16 episodes each at the cpu scale (docs/results.md, "Beyond the paper"); the next seeds
# take their places
PROCEDURAL_SKIP = (4, 15)
SCALES: dict[str, dict[str, Any]] = {
    # synthetic toy pushing data (seconds): the driving logic only
    "toy": {"synthetic": True, "hands": ["ball", "bar"], "tasks": ["push"], "sim_episodes": 6,
            "real_episodes": 6, "train": ["optim.epochs=1", "optim.steps_per_epoch=2"], "seeds": [0],
            "ratios": [0.0, 1.0], "table1": None, "base_fig2": "configs/learn/tiny.yaml",
            "base_fig4": "configs/learn/tiny.yaml", "eval_horizons": [2],
            # the other toy shapes stand in for procedural hands (the driving only, as everything at toy)
            "procedural": {"pool": ["fork", "pad"], "targets": ["ball", "bar"], "tasks": ["push"],
                           "subset_sizes": [1, 2], "subsets_per_size": 1}},
    # the project's simulator at CPU-hour size
    "small": {"synthetic": False, "hands": ["ability", "allegro", "xhand"], "tasks": ["push", "plasticine"],
              "fig2_tasks": ["push"], "sim_episodes": 20,
              "real_episodes": 20, "train": ["optim.epochs=10", "optim.steps_per_epoch=30", "model.hidden=64"],
              "seeds": [0], "ratios": [0.0, 0.5, 1.0, 2.0], "table1": ["--trials", "2"],
              "data_sim": ["envs.push.preset=configs/envs/push_tiny.yaml", "envs.plasticine.preset=configs/envs/plasticine_tiny.yaml"],
              "data_real": ["envs.plasticine.preset=configs/envs/plasticine_tiny.yaml"], "eval_horizons": [5],
              "procedural": {"count": 8, "targets": ["ability", "xhand"], "tasks": ["plasticine"],
                             "subset_sizes": [1, 2, 4, 8], "subsets_per_size": 2}},
    # 2-core CPU, ~1.5 h: the acceptance recipe on plasticine (the task whose model beats the baselines)
    "cpu": {"synthetic": False, "hands": ["ability", "xhand", "allegro", "leap"], "tasks": ["plasticine"],
            "sim_episodes": 16, "real_episodes": 40, "reuse_sim": "runs/acceptance/data_settled",
            "train": ["optim.batch_size=8", "optim.epochs=2", "optim.steps_per_epoch=300", "early_stopping_patience=0",
                      "cpu_threads=1", "device=cpu"],
            "sweep": ["hand_points=64", "eval_first_frame=3", "backend=local", "resources.gpus=0"],
            # plotted: one-step MSE, the paper's Fig. 2 metric; EMD of 50 dough particles is cheap (Fig. 4's
            # measured clouds of ~1000 points are scored by Chamfer only)
            "fig2_sweep": ["share_training=true", "eval_emd=true"],
            # measured clouds: Chamfer loss (Sinkhorn took ~100 s per step on this CPU), 100 of the
            # ~1000 camera points per frame in training (a measured-only step costs ~0.5 s at 100, ~4x
            # a simulated one), scored over 25-step rollouts on every point (the whole episode moves
            # 2.5 noise floors; one frame 0.15). The one-step loss on sparse draws pulls the cloud
            # inward and its bottom up, and the measured models' rollouts contracted to half their
            # size (docs/results.md, Fig. 4 reading): the sampling's pull is subtracted
            # (loss.sampling_debias) and the second half of the run trains 5-step rollouts against 5
            # observed frames (loss.unroll, unroll_after), every ratio alike; one epoch of 600 steps,
            # so the checkpoint is the last (the one-step validation Chamfer prefers the contraction)
            "fig4_train": ["data.resample_points=100", "loss.no_correspondence=chamfer", "loss.sampling_debias=true",
                           "loss.unroll=5", "loss.unroll_after=0.5", "optim.epochs=1", "optim.steps_per_epoch=600"],
            # scored on 300 of each measured frame's points: at 1000 the evaluation of 8 held-out episodes
            # took longer than the trial's training on this CPU (>10 min wall at load 10)
            "fig4_sweep": ["metric=rollout25_chamfer", "eval_points=300"], "eval_horizons_fig4": [10, 25],
            # every ratio of the paper (session 12; 0, 1 and sim-only ran first, and a re-run reuses them)
            # Fig. 4's ratios differ by 0.1-0.3 mm, about a seed's spread (session 14): a second seed
            "seeds": [0], "seeds_fig4": [0, 1], "ratios": [0.0, 0.25, 0.5, 1.0, 2.0, 4.0], "table1": None,
            "base_fig2": "configs/learn/plasticine.yaml", "base_fig4": "configs/learn/plasticine.yaml",
            "data_real": ["envs.plasticine.preset=configs/envs/plasticine_tiny.yaml", "domain.observe.noise.sigma_b=7e-4",
                          "backend=local", "progress=false"],
            "eval_horizons": [5, 10],
            "table_metrics": ["one_step_mse", "rollout10_mse", "one_step_chamfer", "rollout10_chamfer", "rollout10_emd"],
            "table_metrics_fig4": ["one_step_chamfer", "rollout10_chamfer", "rollout25_chamfer"],
            # session 11's run (configs/sweeps/procedural_scaling.yaml): 16 procedural hands, 3 subsets per size
            "procedural": {"count": 16, "targets": ["ability", "xhand"], "tasks": ["plasticine"],
                           "subset_sizes": [1, 2, 4, 8, 16], "subsets_per_size": 3}},
    # the paper's sizes (GPU hours: one trial per GPU)
    "paper": {"synthetic": False, "hands": ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"],
              "tasks": ["push", "plasticine"], "sim_episodes": 100, "real_episodes": 100, "train": [],
              "seeds": [0, 1, 2], "ratios": [0.0, 0.25, 0.5, 1.0, 2.0, 4.0], "table1": ["--trials", "5"],
              "eval_horizons": [5, 10], "gpus": 1,
              # tens of embodiments: 32 procedural hands beside the 4 non-target robot hands
              "procedural": {"count": 32, "targets": ["ability", "xhand"], "tasks": ["plasticine"],
                             "subset_sizes": [1, 2, 4, 8, 16, 32], "subsets_per_size": 3}},
}


def run(cmd: list[str], log: list[str]) -> float:
    """Run one command (its output streams through), record it, return its wall time."""
    # the interpreter as `python` (no machine path in the docs the log goes into)
    log.append(" ".join(shlex.quote("python" if c == sys.executable else c) for c in cmd))
    print("$", log[-1], flush=True)
    t0 = time.time()
    r = subprocess.run(cmd)
    if r.returncode not in (0,):
        raise SystemExit(f"reproduce: command failed (exit {r.returncode}): {log[-1]}")
    return time.time() - t0


def crosshand(*args: str) -> list[str]:
    return [sys.executable, "-m", "crosshand.cli", *args]


def reused_hands(scale: dict) -> list[str]:
    """The hands whose data the scale's reuse_sim folder holds for every task (linked, not generated)."""
    root = scale.get("reuse_sim")
    if not root:
        return []
    return [h for h in scale["hands"] if all((Path(root) / h / t).is_dir() for t in scale["tasks"])]


def link(src: Path, dst: Path) -> list[str]:
    """A relative link dst -> src (src need not exist yet); [] when dst is that link already, the
    command otherwise; SystemExit when dst is something else."""
    import os

    if dst.is_symlink() or dst.exists():
        if not dst.resolve() == src.resolve():
            raise SystemExit(f"reproduce: {dst} exists and is not a link to {src}: move it away or use another --out")
        return []
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.symlink_to(os.path.relpath(src.resolve(), dst.parent.resolve()))
    return [f"ln -s {src} {dst}"]


def link_reused(scale: dict, work: Path) -> list[str]:
    """Link each reused hand's folder into <work>/data/sim (relative links); returns what was done."""
    sim = work / "data" / "sim"
    return [c for h in reused_hands(scale) for c in link(Path(scale["reuse_sim"]) / h, sim / h)]


# ---- beyond the paper: the scaling curve continued with procedural hands --------------------------
def procedural_pool(scale: dict) -> list[str]:
    """The training-only hands of the procedural curve: procedural/<seed> for the first `count` seeds
    not in PROCEDURAL_SKIP (or the scale's own `pool`)."""
    p = scale["procedural"]
    if "pool" in p:
        return list(p["pool"])
    seeds = [s for s in range(p["count"] + len(PROCEDURAL_SKIP)) if s not in PROCEDURAL_SKIP][:p["count"]]
    return [f"procedural/{s}" for s in seeds]


def procedural_root(scale: dict, work: Path) -> Path:
    """Where the procedural hands' data is generated (the synthetic writer adds its sim/ level)."""
    root = work / "data" / "procedural"
    return root / "sim" if scale["synthetic"] else root


def procedural_data_command(scale: dict, work: Path) -> list[str]:
    """The procedural hands' episodes, generated as the robot hands' are (the reused folder's own
    generator config, else the scale's): the same scenes for every hand of the curve."""
    pool = procedural_pool(scale)
    if scale["synthetic"]:
        return [sys.executable, "-m", "crosshand.learn.data.synthetic", "--out", str(work / "data" / "procedural"),
                "--episodes", str(scale["sim_episodes"]), "--embodiments", *pool]
    config = str(Path(scale["reuse_sim"]) / "generate_config.yaml") if scale.get("reuse_sim") else "configs/data/paper.yaml"
    return crosshand("generate", "--config", config, f"out={work / 'data' / 'procedural'}", f"hands=[{', '.join(pool)}]",
                     f"tasks=[{', '.join(scale['procedural']['tasks'])}]", f"episodes={scale['sim_episodes']}",
                     *scale.get("data_sim", []))


def link_procedural(scale: dict, work: Path) -> list[str]:
    """<work>/data/sim_procedural/<hand>: a link to each robot hand's <work>/data/sim/<hand> and to
    each procedural hand's folder of procedural_root (folder names as generate writes them)."""
    from crosshand.sim.generate.config import file_name

    into = work / "data" / "sim_procedural"
    out = [c for h in scale["hands"] for c in link(work / "data" / "sim" / file_name(h), into / file_name(h))]
    return out + [c for h in procedural_pool(scale)
                  for c in link(procedural_root(scale, work) / file_name(h), into / file_name(h))]


def data_commands(scale: dict, work: Path, figures: list[str] = list(FIGURES)) -> list[list[str]]:
    if scale["synthetic"]:
        return [[sys.executable, "-m", "crosshand.learn.data.synthetic", "--out", str(work / "data"),
                 "--episodes", str(scale["sim_episodes"]), "--embodiments", *scale["hands"],
                 "--real", str(scale["real_episodes"])]]
    tasks = "[" + ", ".join(scale["tasks"]) + "]"
    cmds = []
    missing = [h for h in scale["hands"] if h not in reused_hands(scale)]
    if missing:  # the reused folder's own generator config, so every hand has the same scenes
        config = str(Path(scale["reuse_sim"]) / "generate_config.yaml") if scale.get("reuse_sim") else "configs/data/paper.yaml"
        cmds.append(crosshand("generate", "--config", config, f"out={work / 'data' / 'sim'}",
                              f"hands=[{', '.join(missing)}]", f"tasks={tasks}", f"episodes={scale['sim_episodes']}",
                              *scale.get("data_sim", [])))
    if any(f in figures for f in ("fig4", "table1")):
        cmds.append(crosshand("generate", "--config", "configs/data/real_standin.yaml", f"out={work / 'data' / 'real'}",
                              f"domain.labels={work / 'data' / 'real_labels'}", f"episodes={scale['real_episodes']}",
                              *scale.get("data_real", [])))
    return cmds


def _flow(items: list[Any]) -> str:
    return json.dumps(items)


def fig_seeds(fig: str, scale: dict) -> list[int]:
    """A figure's seeds: `seeds_<fig>` of the scale where it has its own, else the scale's `seeds`."""
    return list(scale.get(f"seeds_{fig}", scale["seeds"]))


def sweep_command(fig: str, scale: dict, work: Path, extra: list[str], ray_address: str | None) -> list[str]:
    data = work / "data"
    recipe = "fig2" if fig == "procedural" else fig  # the procedural curve trains and scores as Fig. 2
    train = scale["train"] + scale.get(f"{recipe}_train", [])
    if not any(o.startswith("device=") for o in train):
        train = train + ["device=auto"]
    horizons = scale.get(f"eval_horizons_{recipe}", scale["eval_horizons"])
    common = [f"out_dir={work / fig}", f"seeds={_flow(fig_seeds(fig, scale))}", f"eval_horizons={_flow(horizons)}",
              f"base_overrides={_flow(train)}", *scale.get("sweep", []), *scale.get(f"{recipe}_sweep", [])]
    if scale.get("gpus"):
        common.append(f"resources.gpus={scale['gpus']}")
    if fig == "procedural":  # Fig. 2's recipe at this scale, the sampled subsets of the curve
        p = scale["procedural"]
        cmd = crosshand("sweep", "--config", "configs/sweeps/embodiment_scaling.yaml", *common,
                        f"hands={_flow(scale['hands'])}", f"targets={_flow(p['targets'])}", f"train_pool={_flow(procedural_pool(scale))}",
                        f"subset_sizes={_flow(p['subset_sizes'])}", f"subsets_per_size={p['subsets_per_size']}",
                        "subset_seed=0", f"tasks={_flow(p['tasks'])}",
                        f"data_path={data / 'sim_procedural' / '{hand}' / '{task}'}")
        if scale.get("base_fig2"):
            cmd.append(f"base_config={scale['base_fig2']}")
    elif fig == "fig2":
        cmd = crosshand("sweep", "--config", "configs/sweeps/embodiment_scaling.yaml", *common,
                        f"hands={_flow(scale['hands'])}", f"tasks={_flow(scale.get('fig2_tasks', scale['tasks']))}",
                        f"data_path={data / 'sim' / '{hand}' / '{task}'}")
        if scale.get("base_fig2"):
            cmd.append(f"base_config={scale['base_fig2']}")
    else:
        tasks = [t for t in scale["tasks"] if scale["synthetic"] or t == "plasticine"] or scale["tasks"]
        cmd = crosshand("sweep", "--config", "configs/sweeps/cotrain_ratio.yaml", *common, f"tasks={_flow(tasks)}",
                        f"ratios={_flow(scale['ratios'])}", f"sim_path={data / 'sim' / '*' / '{task}'}",
                        f"real_path={data / 'real' / '*' / '{task}'}")
        if scale.get("base_fig4"):
            cmd.append(f"base_config={scale['base_fig4']}")
    if scale["synthetic"]:
        cmd += ["--backend", "local"]
    elif ray_address:
        cmd += ["--ray-address", ray_address]
    return cmd + extra


def table1_command(scale: dict, work: Path) -> list[str] | None:
    if scale["table1"] is None:
        return None
    trials = work / "fig4" / "trials"
    co = trials / "cot__plasticine__r1__s0" / "checkpoints" / "best.pt"
    hu = trials / "cot__plasticine__r0__s0" / "checkpoints" / "best.pt"
    return [sys.executable, "bench/table1.py", "--cotrain", str(co), "--human", str(hu), "--out",
            str(work / "table1"), *scale["table1"]]


def trial_seconds(sweep_dir: Path) -> tuple[float, int]:
    """(summed wall time, count) of the finished trials of a sweep, from the span each result records:
    a sweep resumed over several invocations is timed whole."""
    spent, n = 0.0, 0
    for f in sorted((sweep_dir / "results").glob("*.json")):
        p = json.loads(f.read_text()).get("placement", {})
        if "start" in p and "end" in p:
            spent, n = spent + p["end"] - p["start"], n + 1
    return spent, n


def section(fig: str, scale_name: str, scale: dict, commands: list[str], seconds: float, work: Path,
            results: Path | None = None) -> str:
    """The markdown of one figure's section (the sweep's own table inline, the plots linked; with
    `results`, the plotted metric's plots are copied beside it, so the document shows them)."""
    title = {"fig2": "Fig. 2: embodiment scaling", "fig4": "Fig. 4: co-training ratio",
             "table1": "Table I: planning with co-trained vs measured-only models",
             "procedural": "Beyond the paper: scaling with procedural hands (`bench/reproduce.py`)"}[fig]
    recipe = "fig2" if fig == "procedural" else fig
    train = scale["train"] + scale.get(f"{recipe}_train", [])
    sweep = scale.get("sweep", []) + scale.get(f"{recipe}_sweep", [])
    spent, n = trial_seconds(work / fig)
    lines = [f"## {title}", "",
             f"Scale `{scale_name}`: hands {', '.join(scale['hands'])}; tasks {', '.join(scale['tasks'])}; "
             f"{scale['sim_episodes']} simulated and {scale['real_episodes']} measured episodes per hand; "
             f"training overrides `{' '.join(train) or '(the presets)'}`"
             + (f"; sweep overrides `{' '.join(sweep)}`" if sweep else "")
             + f"; seeds {fig_seeds(fig, scale)}; {seconds:.0f} s wall for this invocation"
             + (f", {spent:.0f} s wall in the {n} trials' runs (over every invocation that ran them)" if n else "")
             + ".", ""]
    if fig == "procedural":
        p, pool = scale["procedural"], procedural_pool(scale)
        lines += [f"Targets {', '.join(p['targets'])}, each on its own held-out episodes; training subsets of "
                  f"x = {', '.join(map(str, p['subset_sizes']))} hands, {p['subsets_per_size']} per size (subset seed 0), "
                  f"from the other robot hands and {len(pool)} training-only hands ({', '.join(pool)}), the same "
                  f"subsets for every target; plus target-only and all hands; task {', '.join(p['tasks'])}.", ""]
    if reused_hands(scale):
        lines += [f"Simulated data of {', '.join(reused_hands(scale))} reused from `{scale['reuse_sim']}` (linked into "
                  f"`{work / 'data' / 'sim'}`); the other hands generated with its generate_config.yaml.", ""]
    if scale["synthetic"]:
        lines += ["This is the synthetic toy data of `crosshand.learn.data.synthetic`: it checks that the commands run "
                  "and the tables are made; its numbers say nothing about embodiments or co-training.", ""]
    lines += ["```bash", *commands, "```", ""]
    stem = {"fig2": "scaling.md", "fig4": "cotrain.md", "procedural": "scaling.md"}.get(fig)
    metrics = scale.get(f"table_metrics_{recipe}", scale.get("table_metrics"))
    if stem and metrics and (work / fig / "results").is_dir():
        from crosshand.learn.sweep.aggregate import aggregate, load_results, wide_markdown
        from crosshand.learn.sweep.paired import paired_markdown

        kind = "cotrain_ratio" if fig == "fig4" else "embodiment_scaling"
        for m in metrics:  # a table and plot per metric (the sweep wrote its plotted metric's)
            aggregate(work / fig, kind, m, suffix=f"__{m}")
        lines += ["Held-out episodes of the target; mean ± 95% interval over the trials of a row (over subsets "
                  "and seeds for Fig. 2; over seeds, else episodes, for Fig. 4; the baselines' over the held-out episodes); "
                  "bold: below all three baselines in that column.", "",
                  wide_markdown(work / fig, kind, metrics).strip(), ""]
        paired = paired_markdown(load_results(work / fig), kind, metrics)
        if paired:  # the differences the table's intervals hide (learn/sweep/paired.py)
            ref = "the ratio-0 (measured only) trial" if fig == "fig4" else "the target-only trial"
            lines += [f"Paired differences: each trial minus {ref} of its seed, per held-out episode (averaged over "
                      "a row's subsets, then over seeds where a row has several: seed 'all'); mean ± 95% t interval "
                      "over the episodes (lower: episodes below the reference), * where it excludes 0; "
                      "squared errors in m^2, set distances in mm.", "", paired.strip(), ""]
        lines += plot_lines(fig, scale_name, work, results)
    elif stem and (work / fig / stem).is_file():
        lines += [(work / fig / stem).read_text().strip(), ""]
        lines += plot_lines(fig, scale_name, work, results)
    elif fig == "table1" and (work / "table1" / "table1.md").is_file():
        lines += [(work / "table1" / "table1.md").read_text().strip(), ""]
    return "\n".join(lines)


def plot_lines(fig: str, scale_name: str, work: Path, results: Path | None) -> list[str]:
    """Markdown for a figure's plots. The plots live under the run folder (git-ignored), so a results
    document would link to files a reader of the repository does not have: with `results`, the plots
    of the plotted metric (the sweep's own, names without "__<metric>") are copied into
    `<results dir>/figures/` and embedded; the per-metric ones are listed by path."""
    pngs = sorted((work / fig).glob("*.png"))
    if results is None:
        return [f"Plots: `{p}`" for p in pngs] + [""]
    import shutil

    dest = results.parent / "figures"
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for p in pngs:
        if "__" in p.stem:
            out.append(f"Plot of another metric: `{p}`")
            continue
        name = f"{fig}_{scale_name}_{p.name}"
        shutil.copyfile(p, dest / name)
        out.append(f"![{fig}: {p.stem}](figures/{name})")
    return out + [""]


def write_sections(results: Path, sections: dict[str, str]) -> None:
    """Replace (or append) each `<!-- reproduce:<name> -->` ... section; the rest of the file stays."""
    from crosshand.core.sections import write_section

    for name, body in sections.items():
        write_section(results, f"<!-- reproduce:{name} -->", f"<!-- /reproduce:{name} -->", body,
                      new_file="# Results\n\nWritten by `bench/reproduce.py`.\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="small", choices=sorted(SCALES))
    ap.add_argument("--out", default="runs/reproduce", help="data, sweeps and tables")
    ap.add_argument("--only", nargs="+", choices=FIGURES, default=list(FIGURES))
    ap.add_argument("--results", default=None, help="markdown file whose sections to rewrite (e.g. docs/results.md)")
    ap.add_argument("--ray-address", default=None, help="a Ray cluster for generate and the sweeps")
    ap.add_argument("--set", nargs="*", default=[], help="more dotted overrides for every sweep")
    ap.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    args = ap.parse_args(argv)
    scale = SCALES[args.scale]
    work = Path(args.out)
    if "table1" in args.only and scale["table1"] is not None and "fig4" not in args.only \
            and not (work / "fig4" / "results").is_dir():
        raise SystemExit("reproduce: table1 uses the fig4 sweep's checkpoints: run fig4 first (or with it)")
    log: list[str] = []
    plan: list[tuple[str, list[str]]] = [("data", c) for c in data_commands(scale, work, args.only)]
    for fig in args.only:
        if fig == "procedural":
            plan.append((fig, procedural_data_command(scale, work)))
        cmd = table1_command(scale, work) if fig == "table1" else sweep_command(fig, scale, work, args.set, args.ray_address)
        if cmd is not None:
            plan.append((fig, cmd))
    if args.dry_run:
        for name, cmd in plan:
            print(f"{name}: {' '.join(shlex.quote(c) for c in cmd)}")
        return 0
    secs: dict[str, float] = {}
    cmds: dict[str, list[str]] = {"data": link_reused(scale, work)}
    if "procedural" in args.only:
        cmds["procedural"] = link_procedural(scale, work)
    for name, cmd in plan:
        secs[name] = secs.get(name, 0.0) + run(cmd, log)
        cmds.setdefault(name, []).append(log[-1])
    results = Path(args.results) if args.results else None
    sections = {fig: section(fig, args.scale, scale, cmds["data"] + cmds[fig], secs[fig], work, results)
                for fig in args.only if fig in cmds}
    if args.results:
        write_sections(Path(args.results), sections)
        print(f"wrote sections {', '.join(sections)} of {args.results}")
    else:
        for body in sections.values():
            print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
