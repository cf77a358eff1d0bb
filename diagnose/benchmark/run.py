"""The hidden-effect benchmark: build sealed datasets, run the whole loop blind, score with labels.

Sizes (datasets; each episodes of mixed action families, every family three times: the first
calibrates, the other two are held out; tiny and tiny_levels have two families four times, so
that the held-out gain's standard error has 4 degrees of freedom, not 2: its t-quantile gate is
2.78 s.e. there, 4.30 at 2, where a chance gain of the null dataset passed "2 s.e."):
    tiny   floor friction, damping, hardening, gravity tilt at 10x, one null, one out-of-library
    tiny_levels  tiny, the same four effects at 3x, hand adhesion at 10x (eleven datasets, tiny scenes)
    small  every library effect at 1x, 3x and 10x (one seed), 3 null, 1 two-effect, 2 out-of-library
    full   small with 3 seeds, 9 null, 3 two-effect, 6 out-of-library
The diagnosis sees only the data folder; labels (`<out>/labels`) are read after it answered.
Prints one `name=value` line per figure of DIAGNOSE.md's table, with the benchmark's size, and
writes `<out>/results.json` (a row per dataset), `<out>/figures.json` and `<out>/datasets.md` (the
per-dataset table). A dataset whose generation, diagnosis or scoring raises does not end the run:
its row holds the error (and traceback), it counts as a miss in every figure its label puts it in,
and `datasets_failed` names it. Resumable: a finished dataset is kept, a failed one is tried again;
every row records the commit it ran at (`commit`: a resumed run may mix them). The order is the
figures' first: small and full run a null and the 10x out-of-library case, then every effect's 10x
with its 3x right after it, the other nulls, the 3x out-of-library and the two-effect case, and the
1x datasets last (`first`, the CLI's `--first`, moves named datasets to the front); strengths are calibrated when a dataset first needs them, so a run cut short
spent nothing on datasets it never reached. A strength lies inside the candidate's fit range with a
margin (strength.py); a level out of reach there is capped, and the dataset counts at the level it
reached (`strength_capped` lists them).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from crosshand.diagnose import library as lib
from crosshand.diagnose.benchmark import generate as G
from crosshand.diagnose.benchmark import localisation_score as LS
from crosshand.diagnose.benchmark import strength as S

LIBRARY_EFFECTS = ("floor_friction", "damping", "gravity_tilt", "gravity_scale", "hardening",
                   "rate_dependent_yield", "floor_adhesion", "hand_adhesion", "hand_friction", "time_offset", "extrinsic_offset",
                   "depth_bias")
FRAME_DT = 0.02
MEASUREMENT_EFFECTS = ("time_offset", "extrinsic_offset", "depth_bias")
# the calibrated strengths (strength.Strength per effect, level and reference key); until session 11
# `strengths.json` held bare values clipped to the fit's bounds, and until session 12
# `strengths_inside.json` was calibrated on worlds whose hands all started where the first
# world's did (hand_proxy.link_poses): a resumed run must reuse neither
STRENGTH_CACHE = "strengths_hands_placed.json"


def specs(size: str) -> list[G.DatasetSpec]:
    out: list[G.DatasetSpec] = []
    fam = ["press", "push_slide"] * 4
    if size == "test":   # the default test suite's: two datasets, four episodes of ten frames
        fam2 = ["press", "push_slide"] * 2
        out.append(G.DatasetSpec("gravity_tilt_10x_s0", 103, hidden=[("gravity_tilt", 10.0)], families=fam2, n_frames=10))
        out.append(G.DatasetSpec("null_s0", 200, families=fam2, n_frames=10))
        return out
    if size in ("tiny", "tiny_levels"):
        # the order they run in (a run cut short has reached the first): one of each figure first
        ten = [G.DatasetSpec(f"{e}_10x_s0", 100 + i, hidden=[(e, 10.0)], families=fam, n_frames=12)
               for i, e in enumerate(("floor_friction", "damping", "hardening", "gravity_tilt"))]
        three = [G.DatasetSpec(f"{e}_3x_s0", 150 + i, hidden=[(e, 3.0)], families=fam, n_frames=12)
                 for i, e in enumerate(("floor_friction", "damping", "hardening", "gravity_tilt"))]
        levels = size == "tiny_levels"
        out.append(ten[0])
        out.append(G.DatasetSpec("null_s0", 200, families=fam, n_frames=12))
        out.append(G.DatasetSpec("outside_swelling_10x_s0", 300, outside="swelling", outside_level=10.0,
                                 families=fam, n_frames=12))
        if levels:
            out.append(three[0])
        for a, b in zip(ten[1:], three[1:]):     # tiny_levels: each effect's 3x after its 10x
            out += [a, b] if levels else [a]
        if levels:
            out.append(G.DatasetSpec("hand_adhesion_10x_s0", 104, hidden=[("hand_adhesion", 10.0)], families=fam,
                                     n_frames=12))
        return out
    seeds = 1 if size == "small" else 3
    figures_first: list[G.DatasetSpec] = []   # 10x, 3x, null, out-of-library, two-effect
    lowest: list[G.DatasetSpec] = []          # 1x: the weakest figure, run last
    for s in range(seeds):
        by_level: dict[float, list[G.DatasetSpec]] = {1.0: [], 3.0: [], 10.0: []}
        for i, e in enumerate(LIBRARY_EFFECTS):
            for lv in (1.0, 3.0, 10.0):
                by_level[lv].append(G.DatasetSpec(f"{e}_{int(lv)}x_s{s}", 1000 * s + 10 * i + int(lv),
                                                  hidden=[(e, lv)], families=_families(s + i), n_frames=14))
        nulls = [G.DatasetSpec(f"null_s{s}_{k}", 5000 + 10 * s + k, families=_families(k), n_frames=14)
                 for k in range(3)]
        outside = [G.DatasetSpec(f"outside_swelling_{int(lv)}x_s{s}", 7000 + 10 * s + k, outside="swelling",
                                 outside_level=lv, families=fam, n_frames=14) for k, lv in enumerate((3.0, 10.0))]
        two = G.DatasetSpec(f"two_damping_floor_friction_s{s}", 6000 + s,
                            hidden=[("floor_friction", 3.0), ("damping", 3.0)], families=fam, n_frames=14)
        # the order they run in (a run cut short has reached the first): one null and the strong
        # out-of-library case first, then every effect's 10x with its 3x right after it (top-1 and
        # parameter recovery at both levels), the other nulls and out-of-library, the two-effect case
        figures_first += [nulls[0], outside[1]]
        for ten, three in zip(by_level[10.0], by_level[3.0]):
            figures_first += [ten, three]
        figures_first += nulls[1:] + [outside[0], two]
        lowest += by_level[1.0]
    return figures_first + lowest


def run_first(spec_list: list[G.DatasetSpec], first: list[str] | None) -> list[G.DatasetSpec]:
    """`spec_list` with the datasets named in `first` moved to its front, in the order given, and
    the rest in their own order after them: a resumed run that cannot reach every dataset chooses
    which figures its rows cover. The datasets themselves (names, seeds, strengths' reference
    worlds) do not depend on the order, so a reordered run's rows are the same rows."""
    if not first:
        return list(spec_list)
    by_name = {sp.name: sp for sp in spec_list}
    unknown = [n for n in first if n not in by_name]
    if unknown:
        raise ValueError(f"--first: no dataset named {', '.join(unknown)} in this size "
                         f"(its datasets: {', '.join(by_name)})")
    if len(set(first)) != len(first):
        raise ValueError(f"--first names a dataset twice: {', '.join(first)}")
    named = set(first)
    return [by_name[n] for n in first] + [sp for sp in spec_list if sp.name not in named]


def _families(k: int) -> list[str]:
    """Three action families, three episodes each (one calibrates, two are held out)."""
    three = [("press", "push_slide", "pinch"), ("press", "push_slide", "lift_release"),
             ("repeated_press", "push_slide", "pinch")][k % 3]
    return list(three) * 3


def reference_key(spec: G.DatasetSpec) -> str:
    """The reference worlds a dataset's strengths are calibrated on: its own action families (in
    its proportions) and frame count."""
    return "+".join(spec.families) + f"/{spec.n_frames}"


def _strengths(model, spec_list: list[G.DatasetSpec], rig: G.RigConfig, cache: Path,
               only: G.DatasetSpec | None = None) -> tuple[dict, dict]:
    """Strength per (effect, level, reference_key), calibrated once per key on reference worlds of
    that key's action families at the nominal base (a fixed seed, not the dataset's own worlds),
    and the calibration error per (effect, level, reference_key) where one raised (the datasets
    that need that strength fail with it; the cache keeps only strengths).

    `only`: calibrate just the effects that dataset hides, on its key (every level of them that
    `spec_list` asks on that key: one batched solve covers them all). The benchmark calls it per
    dataset, so that a run cut short has not spent its time on the strengths of datasets it
    never reached (size small: 12 effects x 3 levels on 4 keys).

    Why the dataset's own families: how far an effect moves particles depends on the action (a
    floor friction of 0.026 moved them 2.7 mm in reference worlds of press, pinch, push-slide and
    lift-release, 0.50 mm in presses and push-slides: measured), and calibrating the press /
    push-slide datasets on the four-family worlds made their "3x" friction 0.023 and damping 4.2 /s,
    with which even the true model lowers the held-out loss by 3.4% and 2.3% (below the gate's 5%)."""
    known = json.loads(cache.read_text()) if cache.is_file() else {}
    failures: dict[tuple[str, float, str], str] = {}
    need: dict[str, dict[str, set]] = {}
    refs: dict[str, G.DatasetSpec] = {}
    wanted = None if only is None else {n for n, _ in only.hidden} | ({only.outside} if only.outside else set())
    for sp in spec_list:
        key = reference_key(sp)
        if only is not None and key != reference_key(only):
            continue
        refs.setdefault(key, sp)
        for name, lv in list(sp.hidden) + ([(sp.outside, sp.outside_level)] if sp.outside else []):
            if wanted is None or name in wanted:
                need.setdefault(key, {}).setdefault(name, set()).add(lv)
    m = model.solver.materials[model.material_name]
    base = {f"{model.material_name}.E": float(m.E), f"{model.material_name}.yield_stress": float(m.yield_stress)}
    for key, effects in need.items():
        worlds = None
        for name, levels in effects.items():
            missing = [lv for lv in sorted(levels) if f"{name}@{lv}@{key}" not in known]
            if missing:
                try:
                    if worlds is None:
                        worlds = G.episode_worlds(G.DatasetSpec("reference", 0, families=list(refs[key].families),
                                                                n_frames=refs[key].n_frames), np.random.default_rng(0))
                    got = S.calibrate(model, name, worlds, FRAME_DT, rig.sigma, missing, base)
                except Exception as e:  # noqa: BLE001  (the datasets that need it fail, the others run)
                    failures.update({(name, float(lv), key): f"{type(e).__name__}: {e}" for lv in missing})
                    continue
                known.update({f"{name}@{lv}@{key}": v.to_json() for lv, v in got.items()})
                from crosshand.diagnose.session import write_json

                write_json(cache, known)
    out = {}
    for k, v in known.items():
        parts = k.split("@")
        if len(parts) == 3:       # caches of the four-family reference (name@level) are not used
            out[(parts[0], float(parts[1]), parts[2])] = S.Strength(**v)
    return out, failures


def spec_strengths(strengths: dict, spec: G.DatasetSpec) -> dict[tuple[str, float], float]:
    """The (effect, level) -> strength map of one dataset (its reference key's)."""
    key = reference_key(spec)
    return {(n, lv): v for (n, lv, k), v in strengths.items() if k == key}


def attribute_config(size: str, bootstrap_refits: int | None = None):
    """The diagnosis settings of a benchmark size (the test size: three candidates, no substep
    check, no bias correction); `bootstrap_refits` (None: the default) sets the correction's
    refits (0: off)."""
    from crosshand.diagnose.attribute import AttributeConfig
    from crosshand.diagnose.bootstrap import BootstrapConfig

    if size == "test":
        cfg = AttributeConfig(shortlist=2, iterations=2, numerical=False, max_rounds=2,
                              candidates=["floor_friction", "damping", "gravity_tilt"],
                              bootstrap=BootstrapConfig(refits=0))
    else:
        # the grid-resolution check compiles a second engine per process and runs 8x the particles at
        # half the substep: worth it for a user's model, not for every sealed dataset on a CPU
        cfg = AttributeConfig(numerical_grid=False)
    if bootstrap_refits is not None:
        cfg.bootstrap = BootstrapConfig(refits=bootstrap_refits)
    cfg.bootstrap.validate()
    return cfg


def _diagnose(model, files: list[Path], cfg=None) -> tuple[Any, Any, float, Any]:
    """Diagnose the episode files blind: (attribution, replay (the caller closes it), seconds, the
    pooled noise floor the diagnosis used)."""
    from crosshand.diagnose import noise_floor as nf
    from crosshand.diagnose.attribute import attribute
    from crosshand.diagnose.measured import read_measurement
    from crosshand.diagnose.replay import Replay

    t0 = time.time()
    ms = [read_measurement(f) for f in files]
    rp = Replay(model, ms)
    try:
        floor = nf.pooled([nf.estimate(m) for m in ms])
        att = attribute(rp, floor, cfg)
    except BaseException:
        rp.close()          # the solver's buffers go with a failed dataset, not with the run
        raise
    return att, rp, time.time() - t0, floor


def score(results: list[dict[str, Any]]) -> dict[str, Any]:
    """DIAGNOSE.md's figures over the datasets' rows. A failed row (its "error" set) counts as a miss
    in every figure its label puts it in: its level's attribution, the null, out-of-library or
    two-effect figure, and, for a single hidden effect, the error fall, the ratio to the true model,
    the parameter recovery and the localisation (those count a finished dataset only where its
    effect was accepted, or moves particles: a failed one has no answer, so it is not let off)."""
    def frac(xs: list[bool]) -> str:
        return f"{np.mean(xs):.2f} ({sum(xs)}/{len(xs)})" if xs else "n/a (0 datasets)"

    def ok(r: dict[str, Any]) -> bool:
        return not r.get("error")

    single = [r for r in results if len(r["label"]["hidden"]) == 1 and not r["label"]["outside"]]
    by_level = {lv: [r for r in single if dataset_level(r) == lv] for lv in S.LEVELS}
    top1 = {lv: [ok(r) and r["top1"] == r["label"]["hidden"][0][0] for r in rs] for lv, rs in by_level.items()}
    lowest = [ok(r) and r["top1_accepted"] in (None, r["label"]["hidden"][0][0]) for r in by_level[1.0]]
    nulls = [ok(r) and not r["accepted"] for r in results if not r["label"]["hidden"] and not r["label"]["outside"]]
    outside = [ok(r) and (not r["accepted"]) and "unexplained" in r["answer"] for r in results if r["label"]["outside"]]
    entered = [r for r in single if not ok(r) or (r["correct_accepted"] and r["error_fall"] is not None)]
    falls = [r["error_fall"] for r in entered if ok(r)]
    fall_pass = [ok(r) and r["error_fall"] >= 0.5 for r in entered]
    with_ratio = [r for r in single if not ok(r) or (r["correct_accepted"] and r["true_ratio"] is not None)]
    ratio = [r["true_ratio"] for r in with_ratio if ok(r)]
    rec3 = [ok(r) and r["recovery"] <= 0.10 for r in by_level[3.0] if not ok(r) or r["recovery"] is not None]
    rec10 = [ok(r) and r["recovery"] <= 0.05 for r in by_level[10.0] if not ok(r) or r["recovery"] is not None]
    covered = [truth_in_interval(r) for r in single if ok(r) and r["recovery"] is not None]
    covered = [c for c in covered if c is not None]
    # the rows whose reported parameters were bias-corrected (bootstrap), before and after
    corr = [r for r in single if ok(r) and r["recovery"] is not None and uncorrected_recovery(r) is not None]
    moves = [r for r in single if r["label"]["hidden"][0][0] not in MEASUREMENT_EFFECTS]
    loc = [ok(r) and bool(r["localised"]) for r in moves if not ok(r) or r["localised"] is not None]
    moves_ok = [r for r in moves if ok(r)]   # the finished rows the localisation figures score
    baseline = constant_answer_baseline([r for r in moves if ok(r) and r["localised"] is not None])
    two = [ok(r) and set(x[0] for x in r["label"]["hidden"]) <= set(r["accepted"])
           for r in results if len(r["label"]["hidden"]) == 2]
    failed = [r for r in results if not ok(r)]
    # a single hidden effect named first and a further, wrong one accepted after it is not a clean
    # answer ("naming a wrong effect is not"): the attribution and fall figures count the first only
    clean = [ok(r) and r["correct_accepted"] and len(r["accepted"]) == 1 for r in single if not ok(r) or r["correct_accepted"]]
    return {
        "attribution_top1_10x": frac(top1[10.0]), "attribution_top1_3x": frac(top1[3.0]),
        "attribution_1x_correct_or_no_answer": frac(lowest),
        "null_no_effect_accepted": frac(nulls), "outside_library_unexplained": frac(outside),
        "two_effect_both_accepted": frac(two),
        "single_effect_nothing_else_accepted": frac(clean),
        "error_fall_after_adding_median": f"{np.median(falls):.2f} (n={len(falls)})" if falls else "n/a (none accepted)",
        "error_fall_at_least_50pct": frac(fall_pass),
        "error_vs_true_model_ratio_median": f"{np.median(ratio):.3f} (n={len(ratio)})" if ratio else "n/a",
        "error_within_1.25x_true": frac([ok(r) and r["true_ratio"] <= 1.25 for r in with_ratio]),
        "parameter_within_10pct_3x": frac(rec3), "parameter_within_5pct_10x": frac(rec10),
        # does the interval the answer reports hold the truth? (95% intervals: about 0.95 if they
        # are honest; session 12 measured 1/9 on the stored rows: a bias common to all episodes,
        # from the sensor noise, that a jackknife over episodes cannot see: docs/diagnose.md)
        "parameter_truth_in_reported_interval": frac(covered),
        "bias_corrected_rows_truth_in_interval_before_after": (
            f"{frac([truth_in_interval(r, True) for r in corr])} -> {frac([truth_in_interval(r) for r in corr])}"
            if corr else "n/a (no bias-corrected row)"),
        "bias_corrected_rows_recovery_median_before_after": (
            f"{np.median([uncorrected_recovery(r) for r in corr]):.3f} -> {np.median([r['recovery'] for r in corr]):.3f} "
            f"(n={len(corr)})" if corr else "n/a (no bias-corrected row)"),
        "localisation_top_region_overlaps": frac(loc),
        "localisation_constant_answer_baseline": baseline,
        # the two figures a constant answer cannot pass (localisation_score: beside the best constant and chance)
        "localisation_where_not_everywhere": LS.where_not_everywhere(moves_ok),
        "localisation_rank_score": LS.rank_figure(moves_ok),
        "world_model_error_fall": "not measured inside the benchmark (regenerate + init_from fine-tune + threeway, measured once on its floor-friction dataset: docs/diagnose.md)",
        "datasets_failed": (f"{len(failed)} ({'; '.join(r['label']['name'] + ': ' + r['error'] for r in failed)})"
                            if failed else "0"),
        "strength_capped": capped_figure(results),
    }


def truth_in_interval(r: dict[str, Any], uncorrected: bool = False) -> bool | None:
    """Whether every true parameter of a single hidden effect lies inside the all-episode interval
    the answer reported for it (its row's `all_episodes`: base parameters first, the effect's last);
    None where the row has no all-episode estimate. uncorrected: the interval before the bootstrap
    bias correction (None where the row was not corrected)."""
    a = r.get("all_episodes")
    if not a or not r["label"].get("values"):
        return None
    if uncorrected:
        bc = a.get("bias_correction")
        if not bc or "interval_uncorrected" not in bc:
            return None
        a = {"interval": bc["interval_uncorrected"]}
    truth = np.ravel(np.asarray(r["label"]["values"][r["label"]["hidden"][0][0]], float))
    k = len(truth)
    lo, hi = np.asarray(a["interval"][0], float)[-k:], np.asarray(a["interval"][1], float)[-k:]
    return bool(np.all((truth >= lo) & (truth <= hi)))


def uncorrected_recovery(r: dict[str, Any]) -> float | None:
    """A bias-corrected row's parameter recovery before the correction (None: not corrected)."""
    return r.get("recovery_uncorrected")


def dataset_level(r: dict[str, Any]) -> float:
    """The level a single-effect dataset counts at in the figures: the level its strength reached
    on the calibration's reference worlds (strength.level_bin: a 10x asked and capped at 4x counts
    at 3x), or the level asked where the label does not say (labels before session 11, whose
    strengths were never capped: clipped ones were regenerated)."""
    name, asked = r["label"]["hidden"][0]
    lv = (r["label"].get("levels") or {}).get(name)
    return S.level_bin(lv["reached"]) if lv and lv.get("reached") is not None else float(asked)


def capped_figure(results: list[dict[str, Any]]) -> str:
    """The datasets whose hidden strength is not the level asked (strength.calibrate capped it
    inside the fit's range, or the grid's lowest strength moves more), each with what it reached."""
    rows = []
    for r in results:
        for name, lv in (r["label"].get("levels") or {}).items():
            if lv.get("capped"):
                single = len(r["label"]["hidden"]) == 1 and not r["label"]["outside"]
                rows.append(f"{r['label']['name']}: {name} asked {lv['asked']:g}x, reached {lv['reached']:.2g}x "
                            f"({lv['capped']})" + (f", counted at {dataset_level(r):g}x" if single else ""))
    return f"{len(rows)} ({'; '.join(rows)})" if rows else "0"


def constant_answer_baseline(rows: list[dict[str, Any]]) -> str:
    """What always answering one region would score on the same rows (those with acting_regions):
    the region flagged most often, and beside it how many rows could tell a localising rule from a
    constant one (not every region acts). A localisation figure no better than this says nothing."""
    rows = [r for r in rows if r.get("acting_regions")]
    if not rows:
        return "n/a (no dataset with the regions where its effect acts)"
    flagged = [f for f in ((r.get("flagged") or {}).get("region") for r in rows) if f]
    common = max(dict.fromkeys(flagged), key=flagged.count) if flagged else "near floor"
    hits = [common in r["acting_regions"] for r in rows]
    informative = sum(len(r["acting_regions"]) < 3 for r in rows)
    return (f"{np.mean(hits):.2f} ({sum(hits)}/{len(hits)}) always \"{common}\" (the region flagged most often); "
            f"{informative}/{len(rows)} datasets where the effect does not act in every region")


def _score_one(rp, att, label: dict, sigma: float, model) -> dict[str, Any]:
    hidden = [h[0] for h in label["hidden"]]
    accepted = [a["candidate"] for a in att.accepted]
    top1 = att.ranking[0]["candidate"] if att.ranking and (att.ranking[0]["held_out_gain"] or 0) > 0 else None
    out = {"label": label, "answer": att.answer, "accepted": accepted, "top1": top1,
           "top1_accepted": accepted[0] if accepted else None,
           "correct_accepted": bool(hidden) and accepted[:1] == hidden[:1], "error_fall": None,
           "true_ratio": None, "recovery": None, "localised": None, "cost_s": None,
           # the levels the hidden strengths reached (asked, reached, capped: strength.calibrate), and
           # the level a single-effect dataset counts at in the figures
           "levels": label.get("levels"),
           "level_counted": dataset_level({"label": label}) if len(hidden) == 1 and not label["outside"] else None}
    from crosshand.diagnose.evaluate import Evaluator

    ev = Evaluator(rp, sigma)
    held = att.split["held_out"]
    if out["correct_accepted"]:
        before, after = att.held_out_before, att.held_out_after
        if not label["outside"]:
            params = dict(label["true_params"])
            if label["time_offset"]:
                params["observe.time_offset"] = label["time_offset"]
            true = float(np.sum(ev.episode_losses(ev.per_frame([params], held)[0])))
            out["true_ratio"] = float(np.sqrt(after / true))
            # the error above what the true model leaves (sensor noise, the fill, settling: the
            # floor no model can beat), in RMS: the share of it that adding the effect removed
            gap = np.sqrt(before) - np.sqrt(true)
            out["error_fall"] = float((np.sqrt(before) - np.sqrt(after)) / gap) if gap > 0 else None
            out["held_out_losses"] = {"base_refit": before, "with_effect": after, "true_model": true}
        fitted = np.array(att.accepted[0]["theta"], float)
        truth = np.array(label["values"][hidden[0]], float)
        off = np.array(att.accepted[0]["off"], float)
        out["recovery"] = float(np.linalg.norm(fitted - truth) / max(np.linalg.norm(truth - off), 1e-12))
        bc = (att.all_episodes or {}).get("bias_correction")
        if bc and "theta_uncorrected" in bc:   # the same figure before the bootstrap bias correction (the first accepted effect's
            # parameters follow the base's)
            k0 = len(att.all_episodes.get("base") or {})
            raw = np.asarray(bc["theta_uncorrected"], float)[k0:k0 + len(truth)]
            out["recovery_uncorrected"] = float(np.linalg.norm(raw - truth) / max(np.linalg.norm(truth - off), 1e-12))
    if len(hidden) == 1:
        stats = _effect_regions(rp, att, label, sigma)
        out["effect_regions"] = stats
        out["acting_regions"] = acting_regions(stats) if stats else None
        out["localised"] = localised(att.localisation_before.get("top"), stats)
    # every decision's statistics as the attribution logged them (the gates, the Wald and likelihood-
    # ratio arms of identifiability, the base correlation, the bound verdicts): a rejection's reason
    # must be readable from the stored run
    out["log"] = [dict(x) for x in att.log]
    out["flagged"] = att.localisation_before.get("top")
    out["split"] = att.split
    out["all_episodes"] = att.all_episodes
    return out


LOCALISED_SHARE = 0.5    # a region is where the effect acts if its RMS displacement is this share of the largest


def region_displacements(frames: Any, floor_z: float, spacing: float, sigma: float, cfg: Any = None
                         ) -> dict[str, dict[str, float]]:
    """Per region (near hand, near floor, free surface): how the hidden effect moved the surface
    particles there. frames: (with [n, 3], without [n, 3], hand [h, 3]) per frame after the first,
    the same particles simulated with and without the effect. Regions as localise labels the
    measured points (from the positions with the effect); interior particles are left out, no
    measured point is there. Each: n (surface particle-frames), moved (displaced by more than
    sigma), rms_displacement [m]."""
    from crosshand.diagnose.localise import REGIONS, LocaliseConfig, regions
    from crosshand.diagnose.residuals import surface_mask
    from scipy.spatial import cKDTree

    cfg = cfg or LocaliseConfig()
    names = REGIONS[:3]   # the surface regions, in the label order of regions(); interior points are left out
    n = np.zeros(3)
    moved = np.zeros(3)
    ss = np.zeros(3)
    for a, b, hand in frames:
        on_surface = surface_mask(a, spacing)
        pa = a[on_surface]
        disp = np.linalg.norm(pa - b[on_surface], axis=1)
        hd, _ = cKDTree(hand).query(pa)
        lab = regions(pa, hd, floor_z, cfg)
        for i in range(3):
            sel = lab == i
            n[i] += sel.sum()
            moved[i] += np.sum(disp[sel] > sigma)
            ss[i] += np.sum(disp[sel] ** 2)
    return {r: {"n": float(n[i]), "moved": float(moved[i]),
                "rms_displacement": float(np.sqrt(ss[i] / n[i])) if n[i] else 0.0} for i, r in enumerate(names)}


def acting_regions(stats: dict[str, dict[str, float]], share: float = LOCALISED_SHARE) -> list[str]:
    """Where the hidden effect acts: the regions whose RMS displacement of surface particles is at
    least `share` of the largest region's ([] when it moved no particle by more than the noise).

    Why this and not "the flagged region holds >= 20% of the moved particles" (the rule until
    session 10): a dough's bottom layers hold a large share of its surface, and an effect that moves
    the whole object moves them too, so "near floor" held 20% of the moved particles for every
    effect of tiny_levels and a diagnosis that always answered "near floor" passed 9/9. Per
    particle the displacement tells where the effect acts; an effect that moves every region alike
    (a tilt sliding the dough) acts everywhere, and there any region is a right answer."""
    if not stats or sum(v["moved"] for v in stats.values()) == 0:
        return []
    top = max(v["rms_displacement"] for v in stats.values() if v["n"])
    return [r for r, v in stats.items() if v["n"] and v["rms_displacement"] >= share * top]


def _effect_regions(rp, att, label: dict, sigma: float) -> dict[str, dict[str, float]] | None:
    """region_displacements of the hidden effect on the held-out episodes, simulated from their
    measured initial states with the true parameters, with and without it (None for a measurement
    effect: it moves no particle)."""
    from crosshand.diagnose.replay import Job

    if label["time_offset"] or label["hidden"][0][0] in MEASUREMENT_EFFECTS:
        return None
    name = label["hidden"][0][0]
    c = {x.name: x for x in lib.library(rp.model)}[name]
    without = dict(label["true_params"])
    without.update(c.apply(c.off.astype(float), without))
    held = att.split["held_out"]
    jobs = [Job(e, 0, rp.measurements[e].n_frames, p) for p in (label["true_params"], without) for e in held]
    preds = rp.run(jobs)
    n = len(held)
    frames = ((preds[k][t], preds[n + k][t], rp.measurements[e].hand[t])
              for k, e in enumerate(held) for t in range(1, len(preds[k])))
    return region_displacements(frames, rp.floor_z, rp.model.particle_spacing, sigma)


def localised(top: dict[str, Any] | None, stats: dict[str, dict[str, float]] | None) -> bool | None:
    """Is the top flagged region one of the regions where the hidden effect acts (acting_regions)?
    None where there is nothing to score (no flagged region, or the effect moved no particle)."""
    acting = acting_regions(stats) if stats else []
    if top is None or not acting:
        return None
    return top["region"] in acting


def _run_dataset(model, sp: G.DatasetSpec, strengths: dict, data: Path, labels: Path, rig: G.RigConfig,
                 size: str, strength_failures: dict | None = None, bootstrap_refits: int | None = None
                 ) -> dict[str, Any]:
    """Generate one sealed dataset (unless its label exists), diagnose it blind, then score it."""
    from crosshand.core.errors import ConfigError

    truth_file = labels / f"{sp.name}.truth.json"
    if not truth_file.is_file():
        key = reference_key(sp)
        needed = list(sp.hidden) + ([(sp.outside, sp.outside_level)] if sp.outside else [])
        for name, lv in needed:
            why = (strength_failures or {}).get((name, float(lv), key))
            if why:
                raise ConfigError(f"{sp.name}: the strength of {name} at {lv:g}x could not be calibrated: {why}")
        G.write_dataset(model, sp, spec_strengths(strengths, sp), data / sp.name, labels, rig, FRAME_DT,
                        G.BenchPrior())
    files = sorted((data / sp.name).glob("*.h5"))
    cfg = attribute_config(size, bootstrap_refits)
    att, rp, cost, floor = _diagnose(model, files, cfg)
    try:
        label = json.loads(truth_file.read_text())     # read only now, after the answer
        r = _score_one(rp, att, label, floor.sigma, model)
    finally:
        rp.close()
    r["cost_s"] = cost
    r["cost_scene_frames"] = att.cost["scene_frames"]
    r["bootstrap_refits"] = cfg.bootstrap.refits     # 0: the reported parameters are not bias-corrected
    r["error"] = None
    return r


def failed_result(sp: G.DatasetSpec, labels: Path, err: BaseException) -> dict[str, Any]:
    """The row of a dataset whose generation, diagnosis or scoring raised: its error, and the label
    (the sealed one where it was written, else what the spec says is hidden), so that scoring can
    count it as a miss in every figure its label puts it in."""
    import traceback

    truth_file = labels / f"{sp.name}.truth.json"
    if truth_file.is_file():
        label = json.loads(truth_file.read_text())
    else:
        label = {"name": sp.name, "hidden": [[n, lv] for n, lv in sp.hidden], "outside": sp.outside,
                 "values": {}, "time_offset": 0.0}
    message = f"{type(err).__name__}: {err}"
    return {"label": label, "error": message, "traceback": "".join(traceback.format_exception(err)),
            "answer": f"failed: {message}", "accepted": [], "top1": None, "top1_accepted": None,
            "correct_accepted": False, "error_fall": None, "true_ratio": None, "recovery": None,
            "localised": None, "cost_s": None}


def source_commit() -> str:
    """The commit the diagnosis code runs at: $CROSSHAND_COMMIT where set (a run from an exported
    tree, `git archive`, has no repository), else `git rev-parse HEAD` of the checkout holding this
    file, with "-dirty" when its code folders differ from that commit; "unknown" without git."""
    import os
    import subprocess

    if os.environ.get("CROSSHAND_COMMIT"):
        return os.environ["CROSSHAND_COMMIT"]
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                "diagnose", "sim", "crosshand", "configs"], capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def run_benchmark(size: str, out: Path, model_path: str | None = None, bootstrap_refits: int | None = None,
                  first: list[str] | None = None) -> Iterator[str]:
    from crosshand.core.progress import progress_bar
    from crosshand.diagnose.model import load_model
    from crosshand.core.atomic import write_bytes_atomic
    from crosshand.diagnose.session import write_json

    size_specs = specs(size)
    spec_list = run_first(size_specs, first)   # a wrong name fails before the model is built
    model = load_model(model_path or Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml")
    rig = G.RigConfig()
    data, labels = out / "data", out / "labels"
    G.check_sealed(data, labels)
    t_start = time.time()
    commit = source_commit()
    results = []
    done_path = out / "results.json"
    done = json.loads(done_path.read_text()) if done_path.is_file() else {}
    with progress_bar() as bar:
        task = bar.add_task("diagnose bench", total=len(spec_list))
        for sp in spec_list:
            if sp.name in done and not done[sp.name].get("error"):
                results.append(done[sp.name])   # resumable: a finished dataset is not rerun
                bar.advance(task)
                continue
            try:                                # a failed one is tried again on resume
                strengths, strength_failures = _strengths(model, spec_list, rig, labels / STRENGTH_CACHE, only=sp)
                r = _run_dataset(model, sp, strengths, data, labels, rig, size, strength_failures, bootstrap_refits)
            except Exception as e:  # noqa: BLE001  (any dataset's failure is its row, not the run's end)
                r = failed_result(sp, labels, e)
            r["commit"] = commit                # a resumed run's rows may come from several commits
            results.append(r)
            done[sp.name] = r
            write_json(done_path, done)
            bar.advance(task)
    figures = score(results)
    costs = [r["cost_s"] for r in results if r["cost_s"] is not None]
    figures["cost_seconds_per_dataset_median"] = (f"{np.median(costs):.1f} (CPU, {model.scenes} scenes per solve)"
                                                  if costs else "n/a (no dataset finished)")
    figures["benchmark_size"] = (f"{size}: {len(results)} datasets x {len(size_specs[0].families)} episodes x "
                                 f"{size_specs[0].n_frames} frames, "
                                 f"grid {list(model.solver.grid.res)} at dx {model.solver.grid.dx} m, "
                                 f"particle spacing {model.particle_spacing} m; wall {time.time() - t_start:.0f} s")
    write_json(out / "figures.json", figures)
    write_bytes_atomic(out / "datasets.md", dataset_table(results).encode())
    for k, v in figures.items():
        yield f"{k}={v}"


def _fmt(values: Any) -> str:
    return ", ".join(f"{float(v):.4g}" for v in np.ravel(np.asarray(values, float)))


def dataset_row(r: dict[str, Any]) -> str:
    """One markdown row: the dataset and what is hidden, the answer (or the error) with its scored
    figures, and the round-1 held-out gains that decided it."""
    lab = r["label"]
    hidden = "; ".join(f"{n} [{_fmt(v)}]" for n, v in (lab.get("values") or {}).items())
    if not hidden:
        hidden = ", ".join(f"{n} {lv:g}x" for n, lv in lab["hidden"]) or (
            f"{lab['outside']} (outside)" if lab.get("outside") else "nothing hidden")
    for n, lv in (lab.get("levels") or {}).items():
        own = lv.get("reached_own_worlds")
        hidden += (f"; {n} asked {lv['asked']:g}x, reached {lv['reached']:.2g}x" +
                   (f" (capped: {lv['capped']})" if lv.get("capped") else "") +
                   (f", {own:.2g}x on its own episodes" if own is not None else ""))
    if r.get("error"):
        return f"| {lab['name']} ({hidden}) | FAILED: {r['error']} (a miss in every figure it enters) | |"
    ans = r["answer"]
    a = r.get("all_episodes")
    if r["accepted"] and a:
        k = len(a["theta"]) - len(a.get("base") or {})
        ans += f"; all episodes {_fmt(a['theta'][-k:])} [{_fmt(a['interval'][0][-k:])} .. {_fmt(a['interval'][1][-k:])}]"
    if r["recovery"] is not None:
        ans += f" ({100 * r['recovery']:.1f}% off)"
    h = r.get("held_out_losses")
    if h:
        ans += (f"; held-out loss {h['base_refit']:.2f} -> {h['with_effect']:.2f} (true model {h['true_model']:.2f}): "
                f"error fall {r['error_fall']:.2f}, {r['true_ratio']:.3f} of the true model")
    if r["localised"] is not None:
        f = r.get("flagged") or {}
        ans += f"; localisation: {'yes' if r['localised'] else 'no'}" + (
            f" ({f['region']}, {f['phase']})" if f.get("region") else "")
    gains = sorted((x for x in r["log"] if x.get("held_out_gain") is not None and x.get("round") == 1),
                   key=lambda x: -x["held_out_gain"])
    def verdict(x: dict[str, Any]) -> str:
        # "accepted" in a decision's reason means it passed every gate; one round accepts one of those
        if x["reason"] != "accepted":
            return x["reason"]
        return "accepted" if r["accepted"][:1] == [x["candidate"]] else "passed every gate, not chosen"

    decided = "; ".join(f"{x['candidate']} {x['held_out_gain']:.3f} (gate {x['gain_threshold']:.3f}, {verdict(x)})"
                        for x in gains)
    return f"| {lab['name']} ({hidden}) | {ans} | round 1 held-out gains: {decided} |"


def dataset_table(results: list[dict[str, Any]]) -> str:
    rows = "\n".join(dataset_row(r) for r in results)
    return f"| dataset (hidden) | answer | what decided it |\n|---|---|---|\n{rows}\n"
