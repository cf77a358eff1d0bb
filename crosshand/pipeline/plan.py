"""Step 3: both world models plan on a robot hand neither saw (`plan.hand`, not among `sim.hands`,
not the measured human), toward a letter pressed into the dough, in the simulator
(`crosshand plan` machinery, crosshand.plan.closed_loop): observe -> CEM over the hand's
primitives with the model as dynamics -> execute in the simulator -> repeat. Each run writes
step_<k>.png and run.gif of the dough against the target and metrics.json (Chamfer, EMD per step).
One env serves every run (built once: the hand's meshes and the solver compile once).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from crosshand.pipeline.steps import Context, StepResult
from crosshand.pipeline.train import MODELS


def plan_config(cfg: Any, dynamics: str, out: Path):
    from crosshand.core.config import load_config
    from crosshand.core.paths import REPO_ROOT
    from crosshand.plan.closed_loop import PlanRunConfig

    p = cfg.plan
    preset = Path(p.preset)
    plan_cfg = load_config(PlanRunConfig, preset if preset.exists() else REPO_ROOT / preset,
                           [f"env={cfg.env}", f"hand={p.hand}", f"target.letter={p.letter}", f"dynamics={dynamics}",
                            f"planner.samples={p.samples}", f"planner.iterations={p.iterations}",
                            f"replans={p.replans}", f"hold_if_worse={str(p.hold_if_worse).lower()}", f"out={out}",
                            *p.overrides])
    env = Path(plan_cfg.env)
    if not env.exists():
        plan_cfg.env = str(REPO_ROOT / env)
    return plan_cfg


def run(ctx: Context) -> StepResult:
    from crosshand.plan.closed_loop import build_env, run as closed_loop

    folder = ctx.folder("3_plan")
    trained = ctx.records["2_train"]["outputs"]
    runs = {which: str(ctx.path(trained[f"{which} checkpoint"])) for which in MODELS}
    titles = dict(MODELS)
    if ctx.cfg.plan.oracle:
        runs["simulator"] = "simulator"
        titles["simulator"] = "simulator as dynamics (the oracle)"
    res = StepResult()
    env = None
    finals, start = {}, None
    try:
        for which, dynamics in runs.items():
            cfg = plan_config(ctx.cfg, dynamics, folder / which)
            env = env or build_env(cfg)
            m = closed_loop(cfg, progress=bool(ctx.cfg.progress), env=env)
            finals[which], start = m["final"], m["initial"]["cd"]
            held = sum(bool(s.get("held")) for s in m["steps"][1:])
            res.figures[f"{titles[which]}: replans executed / held (no predicted gain)"] = (
                f"{len(m['steps']) - 1 - held} / {held}")
            res.figures[f"{titles[which]}: Chamfer / EMD, start -> end [mm]"] = (
                f"{m['initial']['cd'] * 1e3:.2f} / {m['initial']['emd'] * 1e3:.2f} -> "
                f"{m['final']['cd'] * 1e3:.2f} / {m['final']['emd'] * 1e3:.2f}")
            run_dir = folder / which
            pngs = sorted(run_dir.glob("step_*.png"), key=lambda q: int(q.stem.split("_")[1]))
            if pngs:
                res.outputs[f"{which} final render"] = ctx.rel(pngs[-1])
            if (run_dir / "run.gif").is_file():
                res.outputs[f"{which} GIF"] = ctx.rel(run_dir / "run.gif")
            res.outputs[f"{which} metrics"] = ctx.rel(run_dir / "metrics.json")
    finally:
        if env is not None:
            env.close()
    co, hu = finals["cotrain"]["cd"], finals["human_only"]["cd"]
    word = "lower" if co < hu else ("equal" if co == hu else "not lower")
    res.figures["verdict"] = (f"co-trained final Chamfer {co * 1e3:.2f} mm vs measured-only {hu * 1e3:.2f} mm: "
                              f"{word}; from {start * 1e3:.2f} mm at the start, "
                              f"{'lower' if min(co, hu) < start else 'neither lower'} (one trial each, no interval)")
    p = ctx.cfg.plan
    res.notes.append(f"Letter {p.letter} on the {p.hand} hand, {p.replans} replans of CEM with {p.samples} samples x "
                     f"{p.iterations} iterations; one seed, so a single trial each: a difference this size says "
                     f"nothing without repeats (raise plan.* and run again for intervals).")
    return res
