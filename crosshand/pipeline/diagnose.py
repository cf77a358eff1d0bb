"""Step 4: diagnose the measured data (`crosshand diagnose` compare / localise / attribute /
report / add, through their functions; docs/diagnose.md is the method).

The model is the simulator the robot data came from, written as a diagnosis model
(configs/demo/diagnose_model.yaml: the plasticine env's grid, substep, material and table). It is
compared with the measured episodes (replaying the measured human hand), the excess error is
localised, every library effect the model lacks is fitted and gated on held-out episodes, the
accepted effect is written into a new model, and that model is compared again. Only then are the
sealed labels read, to say whether the answer was the hidden effect.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.pipeline.data import LABELS, MEASURED
from crosshand.pipeline.steps import Context, StepResult

VALUE_TOLERANCE = 0.25   # a fitted hidden parameter within 25% of the mean hidden draw counts as recovered
SUBSTEPS = ("compare the model as given", "localise", "attribute (fit + gates)", "report", "add the effect",
            "compare the new model")


def hidden_truth(labels: Path) -> dict[str, float]:
    """Mean of every hidden draw over the episodes' label files (read after the answer)."""
    draws: dict[str, list[float]] = {}
    for f in sorted(labels.glob("*.json")):
        lab = json.loads(f.read_text()).get("labels", {})
        for k, v in lab.get("prior_draws", {}).items():
            if np.ndim(v) == 0:
                draws.setdefault(k, []).append(float(v))
    return {k: float(np.mean(v)) for k, v in draws.items()}


def one_sided_bounds(accepted: list[dict[str, Any]]) -> dict[str, tuple[str, float]]:
    """Parameter -> (">=" or "<=", its end) for each accepted parameter whose answer is one-sided
    (the loss flat up to the end of its range: the value is a lower or an upper bound, and the point
    fit only says where the range ended)."""
    out: dict[str, tuple[str, float]] = {}
    for a in accepted:
        names, iv = list((a.get("parameters") or {}).keys()), a.get("interval") or []
        for i, side in enumerate(a.get("one_sided") or []):
            if side and i < len(names) and len(iv) == 2:
                if side == "lower bound":
                    out[names[i]] = (">=", float(np.ravel(iv[0])[i]))
                elif side == "upper bound":
                    out[names[i]] = ("<=", float(np.ravel(iv[1])[i]))
    return out


def score(accepted: list[dict[str, Any]], truth: dict[str, float]) -> tuple[bool | None, str]:
    """Was the hidden effect named: an accepted candidate fits the hidden parameter itself. Its value
    counts as recovered when a point answer lies within VALUE_TOLERANCE of the hidden mean, and a
    one-sided answer (mu >= a) when the hidden mean lies inside it."""
    if not truth:
        return None, "no sealed labels found"
    named = {}
    for a in accepted:
        for k, v in (a.get("parameters") or {}).items():
            named[k] = v
    hits = [k for k in truth if k in named]
    if hits:
        bounded = one_sided_bounds(accepted)
        parts, far = [], []
        for k in hits:
            if k in bounded:
                rel, end = bounded[k]
                inside = truth[k] >= end if rel == ">=" else truth[k] <= end
                parts.append(f"{k}: {k} {rel} {end:.4g} (one-sided; the point fit {named[k]:.4g} is where its "
                             f"range ended), hidden {truth[k]:.4g} (mean over episodes)")
                if not inside:
                    far.append(f"{k} hidden {truth[k]:.4g} outside {rel} {end:.4g}")
            else:
                parts.append(f"{k}: fitted {named[k]:.4g}, hidden {truth[k]:.4g} (mean over episodes)")
                e = abs(named[k] - truth[k]) / abs(truth[k]) if truth[k] != 0 else 0.0
                if e > VALUE_TOLERANCE:
                    far.append(f"{k} {e:.0%} off")
        n_bounded = len(bounded.keys() & set(hits))
        how = ([f"within {VALUE_TOLERANCE:.0%}"] if n_bounded < len(hits) else []) + (
            ["inside its one-sided interval"] if n_bounded else [])
        value = f"its value recovered {' / '.join(how)}" if not far else "its value NOT recovered (" + ", ".join(far) + ")"
        return True, f"the hidden effect was named, {value}; " + "; ".join(parts)
    hidden = ", ".join(f"{k} = {v:.4g}" for k, v in truth.items())
    got = ", ".join(a["candidate"] for a in accepted) or "nothing"
    return False, f"the hidden effect was NOT named (accepted: {got}; hidden: {hidden})"


def interval_misses(accepted: list[dict[str, Any]], truth: dict[str, float]) -> list[str]:
    """'<param> hidden h, interval [lo, hi]' for each accepted one-parameter candidate whose hidden
    value (mean over episodes) falls outside the interval the fit reports ([[lo], [hi]]; a one-sided
    answer's interval is open on the side where its range ended)."""
    out = []
    for a in accepted:
        names, iv = list((a.get("parameters") or {}).keys()), a.get("interval") or []
        if len(names) == 1 and names[0] in truth and len(iv) == 2 and all(np.size(b) == 1 for b in iv):
            lo, hi, h = float(np.ravel(iv[0])[0]), float(np.ravel(iv[1])[0]), truth[names[0]]
            side = (a.get("one_sided") or [None])[0]
            lo, hi = (-np.inf, hi) if side == "upper bound" else (lo, np.inf) if side == "lower bound" else (lo, hi)
            if not lo <= h <= hi:
                out.append(f"{names[0]} hidden {h:.4g}, interval [{lo:.4g}, {hi:.4g}]")
    return out


def nearest_rejected(log: list[dict[str, Any]]) -> str:
    """The fitted, rejected candidate with the largest held-out gain, in words: what it fitted, how far
    it lowered the held-out loss, and which gate(s) it failed ('' when none was fitted and rejected)."""
    fitted = [e for e in log if not e.get("accepted") and e.get("gates") and e.get("held_out_gain") is not None]
    if not fitted:
        return ""
    e = max(fitted, key=lambda x: float(x["held_out_gain"]))
    failed = [g for g, ok in e["gates"].items() if not ok]
    params = ", ".join(f"{k} = {float(v):.4g}" for k, v in (e.get("parameters") or {}).items())
    text = (f"{e['candidate']} ({params}{', at its bound' if e.get('at_bound') else ''}): held-out loss "
            f"{float(e.get('held_out_loss_before', float('nan'))):.4g} -> {float(e.get('held_out_loss', float('nan'))):.4g}, "
            f"failed the {', '.join(failed) or '(no)'} gate(s)")
    iv = e.get("interval") or []
    if "identifiable" in failed and len(iv) == 2 and all(np.size(b) == 1 for b in iv):
        text += f" (its interval [{float(np.ravel(iv[0])[0]):.3g}, {float(np.ravel(iv[1])[0]):.3g}])"
    return text


def verdict(rms_before: float, rms_after: float, accepted: list[dict[str, Any]], sentence: str) -> str:
    """One plain sentence: did an added effect make the error fall (a fall from the base refit alone,
    with no effect accepted, is said to be that)."""
    change = f"{rms_before * 1e3:.3f} -> {rms_after * 1e3:.3f} mm"
    if not accepted:
        return f"no effect accepted, so nothing was added (RMS {change} from refitting E and yield alone); {sentence}"
    fell = "falls" if rms_after < rms_before else "does NOT fall"
    names = ", ".join(a["candidate"] for a in accepted)
    return f"{names} added: the error {fell}, RMS {change}; {sentence}"


def run(ctx: Context) -> StepResult:
    from crosshand.core.config import save_config
    from crosshand.core.paths import REPO_ROOT
    from crosshand.core.progress import progress_bar
    from crosshand.diagnose import noise_floor as nf
    from crosshand.diagnose.attribute import AttributeConfig, attribute
    from crosshand.diagnose.bootstrap import BootstrapConfig
    from crosshand.diagnose.compare import compare
    from crosshand.diagnose.library import apply_to_model
    from crosshand.diagnose.localise import localise
    from crosshand.diagnose.replay import Replay
    from crosshand.diagnose.report import render
    from crosshand.diagnose.session import jsonable, load, write_json
    from crosshand.sim import backend

    d = ctx.cfg.diagnose
    folder = ctx.folder("4_diagnose")
    data = ctx.folder("1_data") / MEASURED
    model_path = Path(d.model) if Path(d.model).exists() else REPO_ROOT / d.model
    backend.init("cpu")
    res = StepResult()
    bar = progress_bar() if ctx.cfg.progress else None
    if bar:
        bar.start()
        task = bar.add_task("diagnose", total=len(SUBSTEPS))

    def tick(k: int) -> None:
        if bar:
            bar.update(task, completed=k, description=f"diagnose: {SUBSTEPS[min(k, len(SUBSTEPS) - 1)]}")
    try:
        tick(0)
        model, ms = load(str(model_path), [str(data)])
        replay = Replay(model, ms)
        floor = nf.pooled([nf.estimate(m) for m in ms])
        given = compare(replay, window=d.window, floor=floor)
        write_json(folder / "compare_before.json", given.summary())
        tick(1)
        loc = localise(compare(replay, window=0, floor=floor), replay.floor_z)
        write_json(folder / "localise.json", loc)
        tick(2)
        att = attribute(replay, floor, AttributeConfig(fitter=d.fitter, shortlist=d.shortlist,
                                                       max_rounds=d.max_rounds, numerical=d.numerical,
                                                       bootstrap=BootstrapConfig(refits=d.bootstrap_refits)))
        write_json(folder / "attribution.json", att.to_json())
        tick(3)
        base = compare(replay, params=dict(att.base_fit["parameters"]), window=d.window, floor=floor)
        after = compare(replay, params=att.final_overrides, window=0, floor=floor) if att.accepted else None
        render(folder / "report.html", f"Diagnosis of {len(ms)} measured episode(s) against {model_path.name}",
               base, localise(base, replay.floor_z), att, after,
               localise(after, replay.floor_z) if after is not None else None)
        replay.close()
        tick(4)
        new = apply_to_model(model, att.final_overrides)
        save_config(new, folder / "model_with_effect.yaml")
        tick(5)
        replay2 = Replay(new, ms)
        fixed = compare(replay2, window=d.window, floor=floor)
        replay2.close()
        write_json(folder / "compare_after.json", fixed.summary())
        tick(6)
    finally:
        if bar:
            bar.stop()
    s0, s1 = given.summary(), fixed.summary()
    truth = hidden_truth(ctx.folder("1_data") / LABELS)
    named, sentence = score(jsonable(att.accepted), truth)
    top = loc.get("top") or {}
    res.figures["noise floor [mm]"] = f"{s0['noise_floor_m'] * 1e3:.3f} ({s0['noise_floor_source']})"
    res.figures["where the model fails (top region x phase)"] = (
        f"{top['region']}, during {top['phase']}: excess {top['excess']:.2f} x the floor, {top['direction']}"
        if top else "no region stands out")
    res.figures["answer"] = att.answer
    res.figures["accepted"] = [{"effect": a["candidate"], "parameters": a.get("parameters"),
                                "held-out gain": a.get("held_out_gain")} for a in att.accepted]
    res.figures["RMS error, model as given -> with the effect added [mm]"] = (
        f"{s0['rms_m'] * 1e3:.3f} -> {s1['rms_m'] * 1e3:.3f} (excess {s0['excess']:.2f} -> {s1['excess']:.2f} "
        f"x the noise floor; all {len(ms)} episodes)")
    res.figures["held-out loss, base refit -> with the effect"] = f"{att.held_out_before:.4g} -> {att.held_out_after:.4g}"
    res.figures["scored against the sealed labels"] = sentence
    res.figures["verdict"] = verdict(s0["rms_m"], s1["rms_m"], att.accepted, sentence)
    if s0["excess"] < 1.25:
        res.notes.append(f"The model as given is already within {s0['excess']:.2f} x the noise floor of the "
                         f"measurements: at this scale the hidden effect moves the measured surface by less than "
                         f"the sensor noise, so no gate can pass. A stronger hidden effect (measured.hidden), "
                         f"more points or longer episodes make it visible.")
    near = nearest_rejected(jsonable(att.to_json()).get("log", []))
    if near:
        res.figures["the best rejected candidate"] = near
    if not att.accepted:
        res.notes.append("No effect passed the gates: the model file written is the base refit only, so any "
                         "change in error is the refit of E and yield stress, not an added effect.")
    elif named is False:
        res.notes.append("The diagnosis accepted an effect that is not the hidden one: the error may fall "
                         "while the explanation is wrong.")
    outside = interval_misses(jsonable(att.accepted), truth)
    if outside:
        res.notes.append("The hidden value lies outside the fit's own interval (" + "; ".join(outside) + "): the "
                         "effect is named, its size is not measured, and the interval is overconfident.")
    res.notes.append("The RMS before/after is over every episode (calibration ones included); the held-out loss "
                     "is over the held-out episodes only, the fairer figure.")
    for name in ("report.html", "attribution.json", "compare_before.json", "compare_after.json", "localise.json",
                 "model_with_effect.yaml"):
        res.outputs[name] = ctx.rel(folder / name)
    return res
