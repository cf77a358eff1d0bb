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
    if p.table_friction is not None:   # after the preset's own env overrides: the demo's world wins
        plan_cfg.env_overrides = [*plan_cfg.env_overrides, f"floor_friction={p.table_friction}"]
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
    finals, start, all_steps = {}, None, {}
    try:
        for which, dynamics in runs.items():
            cfg = plan_config(ctx.cfg, dynamics, folder / which)
            env = env or build_env(cfg)
            m = closed_loop(cfg, progress=bool(ctx.cfg.progress), env=env)
            finals[which], start, all_steps[which] = m["final"], m["initial"]["cd"], m["steps"]
            held = sum(bool(s.get("held")) for s in m["steps"][1:])
            res.figures[f"{titles[which]}: replans executed / held (no predicted gain)"] = (
                f"{len(m['steps']) - 1 - held} / {held}")
            res.figures[f"{titles[which]}: each replan, predicted vs observed Chamfer [mm]"] = replan_lines(m["steps"])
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
    # compared as shown (0.01 mm): two runs that executed the same press differ in float rounding only
    a, b = round(co * 1e5), round(hu * 1e5)
    word = "lower" if a < b else ("equal" if a == b else "not lower")
    lower = [titles[w].split(" (")[0] for w, f in finals.items() if f["cd"] < start]
    oracle = (f"; the simulator oracle {finals['simulator']['cd'] * 1e3:.2f} mm" if "simulator" in finals else "")
    idle = [titles[w].split(" (")[0] for w, rows in all_steps.items() if rows[1:] and all(r.get("held") for r in rows[1:])]
    res.figures["verdict"] = (f"co-trained final Chamfer {co * 1e3:.2f} mm vs measured-only {hu * 1e3:.2f} mm: "
                              f"{word}{oracle}; from {start * 1e3:.2f} mm at the start, lower for: "
                              f"{', '.join(lower) if lower else 'none'}"
                              + (f"; held every replan (its final is the start): {', '.join(idle)}" if idle else "")
                              + " (one trial each, no interval)")
    p = ctx.cfg.plan
    floor = target_floor(plan_config(ctx.cfg, "simulator", folder / "floor").target)
    res.figures["the target's own scale: two samplings of the letter / the letter vs the unpressed slab [mm]"] = (
        f"{floor[0] * 1e3:.2f} / {floor[1] * 1e3:.2f} (a final Chamfer can only fall from about the second "
        f"toward the first)")
    if not lower:
        res.notes.append(no_gain_note(start, floor, all_steps))
    if p.table_friction is not None:
        res.notes.append(f"The robot presses on a table of Coulomb friction {p.table_friction:g} (plan.table_friction: "
                         f"the measured world's grip), not on the frictionless table of the robots' simulated data, "
                         f"where a press sets the dough gliding and the Chamfer depends on when it is observed.")
    res.notes.append(f"Letter {p.letter} on the {p.hand} hand, {p.replans} replans of CEM with {p.samples} samples x "
                     f"{p.iterations} iterations; one seed, so a single trial each: a difference this size says "
                     f"nothing without repeats (raise plan.* and run again for intervals).")
    return res


def replan_lines(steps: list[dict[str, Any]]) -> list[str]:
    """One line per replan of a closed loop's metrics steps: what the dynamics predicted the best plan
    would bring the Chamfer to, from what the observed dough had, and (when executed) what the
    simulator then gave: the model's own error on this hand, which the hold rule trusts."""
    out = []
    for s in steps[1:]:
        now, pred, seen = s.get("cost_before"), s.get("predicted_cost"), s.get("cd")
        if now is None or pred is None:
            continue
        head = f"replan {s['step']}: predicted {pred * 1e3:.2f} from {now * 1e3:.2f}"
        if s.get("held"):
            out.append(f"{head}: held (no predicted gain), stays {seen * 1e3:.2f}")
        else:
            names = "+".join(p["name"] for p in s.get("plan", [])[:s.get("executed", 1)]) or "plan"
            out.append(f"{head}: executed {names}, observed {seen * 1e3:.2f} (prediction off by "
                       f"{(seen - pred) * 1e3:+.2f})")
    return out


def no_gain_note(start: float, floor: tuple[float, float], steps: dict[str, list[dict[str, Any]]]) -> str:
    """Why no run lowered the Chamfer, in the run's own numbers [m]: how much of it the letter is
    worth at all (the unpressed slab's Chamfer minus a second sampling's), how far the start is from
    the unpressed slab, and the executed presses' predicted gains against what they did."""
    same, flat = floor
    text = (f"Planning did not lower the Chamfer. The letter itself is worth only {(flat - same) * 1e3:.2f} mm of "
            f"it at this point count (the unpressed slab {flat * 1e3:.2f} mm vs a second sampling of the letter "
            f"{same * 1e3:.2f} mm), and the settled dough starts {(start - flat) * 1e3:+.2f} mm from the unpressed "
            f"slab.")
    gains, outcomes = [], []
    for rows in steps.values():
        for r in rows[1:]:
            if not r.get("held") and r.get("cost_before") is not None and r.get("predicted_cost") is not None:
                gains.append(r["cost_before"] - r["predicted_cost"])
                outcomes.append(r["cost_before"] - r["cd"])
    if gains:
        text += (f" The {len(gains)} executed press(es) were predicted to gain "
                 + ", ".join(f"{g * 1e3:.2f}" for g in gains) + " mm and gained "
                 + ", ".join(f"{g * 1e3:+.2f}" for g in outcomes) + " mm: the hold rule executes any predicted gain, "
                 "however small against the model's own error on a hand it never saw.")
    else:
        text += " Every replan held: no sampled press was predicted to help."
    return text


def target_floor(target_cfg: Any) -> tuple[float, float]:
    """(Chamfer between two farthest-point samplings of the target letter, Chamfer between the letter
    and the same slab unpressed) [m]: the range a plan's final Chamfer can move in."""
    import copy

    from crosshand.plan.costs import chamfer_np
    from crosshand.plan.targets import make_target

    a = make_target(target_cfg).points
    other = copy.deepcopy(target_cfg)
    other.seed = int(target_cfg.seed) + 1
    b = make_target(other).points
    other.depth = 0.0
    flat = make_target(other).points
    return chamfer_np(a, b), chamfer_np(a, flat)
