"""The loop on one small sealed hidden-effect dataset, in the default suite.

Three presses and three push-slides (one of each calibrates, the other four are held out) of a dough on a
table that is tilted by (tx, ty) = 0.03 (1.7 deg: on the frictionless table the dough drifts ~6 mm
in the 0.2 s of an episode, ~7x the rig's 0.8 mm depth noise), which the model lacks, seen through
the benchmark's virtual depth rig. With the tilt in the library the loop must accept it (and no
floor friction beside it) and recover its direction; with a library that lacks it (floor friction
and hardening: the first could absorb a sideways drift in the pushes) it must accept nothing.
Small: 8 scenes per batched solve, 10 frames, two candidates, one round. Three episodes per kind,
not two: with one held-out episode per kind the held-out gain's standard error has one degree of
freedom and the gate asks t_{0.975,1} = 12.7 s.e.; measured there, the tilt's gain of 0.51 (held-out
loss 2.90 -> 1.42) at s.e. 0.051 failed it. With two per kind it has two (4.30 s.e.).
"""
import json
from pathlib import Path

import numpy as np
import pytest

MODEL = Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml"
TILT = 0.03


@pytest.fixture(scope="module")
def dataset(ti_backend, tmp_path_factory):
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.model import load_model

    model = load_model(MODEL)
    model.scenes = 8
    out = tmp_path_factory.mktemp("fast_bench")
    spec = G.DatasetSpec("gravity_tilt_fast", 43, hidden=[("gravity_tilt", 10.0)],
                         families=["press", "push_slide"] * 3, n_frames=10)
    G.write_dataset(model, spec, {("gravity_tilt", 10.0): TILT}, out / "data", out / "labels",
                    G.RigConfig(), 0.02, G.BenchPrior())
    return model, sorted((out / "data").glob("*.h5")), out


def _attribute(model, files, candidates):
    from crosshand.diagnose.attribute import AttributeConfig
    from crosshand.diagnose.benchmark.run import _diagnose

    # polish=0: the accepted fit is not iterated further (minutes on two shared cores; measured in
    # docs/diagnose.md on the floor-friction dataset)
    from crosshand.diagnose.bootstrap import BootstrapConfig

    # no bias correction here (its own test below): the figures measured before it stay comparable
    cfg = AttributeConfig(shortlist=len(candidates), iterations=2, numerical=False, max_rounds=1,
                          candidates=candidates, polish=0, bootstrap=BootstrapConfig(refits=0))
    att, rp, _, _ = _diagnose(model, files, cfg)
    rp.close()
    return att


def test_hidden_gravity_tilt_is_found_and_its_direction_recovered(dataset):
    model, files, out = dataset
    assert not list((out / "data").rglob("*.json"))          # the labels stay out of the data folder
    att = _attribute(model, files, ["gravity_tilt", "floor_friction"])
    assert [a["candidate"] for a in att.accepted] == ["gravity_tilt"], att.answer
    assert att.ranking[0]["candidate"] == "gravity_tilt"
    truth = np.array(json.loads((out / "labels" / "gravity_tilt_fast.truth.json").read_text())
                     ["values"]["gravity_tilt"])
    assert np.linalg.norm(truth) == pytest.approx(TILT)
    fitted = np.array(att.accepted[0]["theta"])
    # measured: 24% of |tilt| off (the base refit and two Gauss-Newton iterations); a wrong
    # direction or a fit stuck at the off value is 100% or more
    assert np.linalg.norm(fitted - truth) < 0.35 * TILT, (fitted, truth)
    assert att.held_out_after < 0.7 * att.held_out_before


def test_the_replay_starts_from_a_settled_object(dataset):
    # the fill is cut half a spacing above the table; settled first (model.settle_time), the
    # replay's rest frames are at rest: measured 0.005 mm RMS motion after a 0.4 s settle, 0.13 mm
    # after 0.2 s; unsettled the lattice drops 1.6-2.6 mm in the first two frames
    from crosshand.diagnose.measured import read_measurement
    from crosshand.diagnose.replay import Job, Replay

    model, files, _ = dataset
    assert model.settle_time > 0.0
    moved = {}
    for settle in (model.settle_time, 0.0):
        m = model.copy()
        m.settle_time = settle
        rp = Replay(m, [read_measurement(files[0])])
        x = rp.run([Job(0, 0, 3, {})])[0]
        rp.close()
        moved[settle] = float(np.sqrt(np.mean(np.sum((x[1:] - x[0]) ** 2, axis=-1))))
    assert moved[model.settle_time] < 1e-4 < 5e-4 < moved[0.0], moved


def test_a_library_without_the_effect_accepts_nothing(dataset):
    model, files, _ = dataset
    att = _attribute(model, files, ["floor_friction", "hardening"])
    assert att.accepted == [], att.answer
    assert "missing effect" not in att.answer
    # for this library the tilt is an out-of-library effect: a structured residual is left, and said
    assert att.answer.startswith("unexplained residual"), (att.answer, att.localisation_after["structure"])


@pytest.mark.slow  # a second dataset and diagnosis: minutes more on two shared cores
@pytest.mark.parametrize("effect", ["extrinsic_offset"])
def test_rig_errors_made_by_the_observer_are_found_and_recovered(ti_backend, tmp_path, effect):
    # a depth bias is not here: a cloud read b too far shows a smaller, lower dough that the fill
    # follows (the bottom is never seen), so only the hand's contact timing tells it; measured: a
    # 4 mm bias (5x the noise) was not accepted
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.model import load_model

    model = load_model(MODEL)
    model.scenes = 8
    size = 0.004    # 5x the rig's depth noise
    # three episodes per kind, as the tilt's dataset: with two, one held-out episode per kind leaves
    # the gain's s.e. one degree of freedom and the gate asks t_{0.975,1} = 12.7 s.e.; measured
    # there, the offset's held-out gain of 0.305 (s.e. 0.056) failed its gate of 0.710, a fit
    # within 0.4 mm of the truth's horizontal offset. With three: gain 0.537, gate 0.249 (2 dof)
    spec = G.DatasetSpec(f"{effect}_fast", 47, hidden=[(effect, 5.0)], families=["press", "push_slide"] * 3,
                         n_frames=8)
    G.write_dataset(model, spec, {(effect, 5.0): size}, tmp_path / "data", tmp_path / "labels",
                    G.RigConfig(), 0.02, G.BenchPrior())
    truth = np.array(json.loads((tmp_path / "labels" / f"{effect}_fast.truth.json").read_text())["values"][effect])
    assert np.linalg.norm(truth) == pytest.approx(size)
    att = _attribute(model, sorted((tmp_path / "data").glob("*.h5")), [effect, "floor_friction"])
    assert [a["candidate"] for a in att.accepted][:1] == [effect], att.answer
    fitted = np.array(att.accepted[0]["theta"])
    if effect == "extrinsic_offset":
        # the height of the cloud is not separable from the height of the object (its bottom is
        # never seen: a cloud displaced down fills a lower dough, one layer less or not), so only
        # the horizontal offset is held to the truth; measured: 0.93 mm off a 3.17 mm horizontal
        # offset (all episodes, four Gauss-Newton iterations), direction within 10 degrees
        fitted, truth = fitted[:2], truth[:2]
        cos = fitted @ truth / (np.linalg.norm(fitted) * np.linalg.norm(truth))
        assert cos > 0.9 and np.linalg.norm(fitted - truth) < 0.5 * np.linalg.norm(truth), (fitted, truth)


@pytest.mark.slow  # a second dataset and diagnosis: minutes more on two shared cores
def test_a_null_dataset_gets_no_effect_and_is_not_called_unexplained(ti_backend, tmp_path):
    """Nothing hidden: no effect accepted, and the residual (sensor noise, the fill's trace) is not
    reported as an unexplained structured one either ("no confident answer"). Measured on the
    benchmark's tiny null dataset: a coherent part of 0.029 floor^2 after the hand acts, against
    the 0.25 that counts as structured."""
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.model import load_model

    model = load_model(MODEL)
    model.scenes = 8
    spec = G.DatasetSpec("null_fast", 53, families=["press", "push_slide"] * 3, n_frames=8)
    G.write_dataset(model, spec, {}, tmp_path / "data", tmp_path / "labels", G.RigConfig(), 0.02, G.BenchPrior())
    att = _attribute(model, sorted((tmp_path / "data").glob("*.h5")), ["gravity_tilt", "floor_friction", "damping"])
    assert att.accepted == [], att.answer
    assert att.answer.startswith("no confident answer"), att.answer
    from crosshand.diagnose.attribute import AttributeConfig

    st = att.localisation_after["structure"]["acting"]
    assert st["coherent_ms"] < 0.5 * AttributeConfig().unexplained_coherent, st


def test_the_bias_corrections_copies_lie_on_the_models_surface(dataset):
    """diagnose.bootstrap's synthetic copy of measured episodes, made without noise by the true
    model: every measured point within 4 floors of the prediction is moved along its view ray onto
    the predicted surface (signed distance 0 to the bisection's rounding, 1e-9 m against the 0.8 mm
    noise), the others (outliers) stay exactly where they were measured. A copy left at the data,
    made at other parameters, or moved off the ray's crossing fails."""
    from crosshand.diagnose import bootstrap as bs
    from crosshand.diagnose import noise_floor as nf
    from crosshand.diagnose.measured import read_measurement
    from crosshand.diagnose.replay import Job, Replay
    from crosshand.diagnose.residuals import signed_distance

    model, files, out = dataset
    label = json.loads((out / "labels" / "gravity_tilt_fast.truth.json").read_text())
    params = label["true_params"]
    ms = [read_measurement(f) for f in files[:2]]
    rp = Replay(model, ms)
    floor = nf.pooled([nf.estimate(m) for m in ms]).sigma
    try:
        copy = bs.replica_measurements(rp, params, [0, 1], 0.0, 1, np.random.default_rng(0), floor=floor)[0]
        preds = rp.run([Job(e, 0, ms[e].n_frames, params) for e in (0, 1)])
    finally:
        rp.close()
    sp, off = model.particle_spacing, model.surface
    on, n_out = [], 0
    for e in (0, 1):
        for t in range(ms[e].n_frames):
            d = signed_distance(ms[e].points(t), preds[e][t], sp, off)
            c = signed_distance(copy[e].points(t), preds[e][t], sp, off)
            out_ = np.abs(d) > 4 * floor
            np.testing.assert_array_equal(copy[e].points(t)[out_], ms[e].points(t)[out_])
            on.append(np.abs(c[~out_]) < 1e-9)
            n_out += int(out_.sum())
    on = np.concatenate(on)
    # measured: 99.9% on the surface; the rest are rays that do not cross it within reach, moved to
    # the nearest ball instead (on the body's surface only outside it)
    assert on.mean() > 0.98, on.mean()
    assert n_out < 0.05 * len(on)


def test_the_corrected_estimate_is_the_refits_reflection(dataset):
    """bias_corrected_estimate on three episodes of the tilt dataset (one Gauss-Newton iteration,
    two copies refitted side by side on the replay's own engine): theta_c = 2 theta_hat - mean of
    the refits (clipped to the bounds) for every parameter not at a bound whose shift the refits
    resolve (2 standard errors), theta_hat elsewhere; the interval holds it, and the uncorrected
    estimate is kept in the record."""
    from crosshand.diagnose import library as lib
    from crosshand.diagnose import noise_floor as nf
    from crosshand.diagnose.bootstrap import BootstrapConfig, bias_corrected_estimate
    from crosshand.diagnose.estimate import over_all_episodes
    from crosshand.diagnose.evaluate import Evaluator
    from crosshand.diagnose.fit import Parts
    from crosshand.diagnose.measured import read_measurement
    from crosshand.diagnose.replay import Replay

    model, files, out = dataset
    label = json.loads((out / "labels" / "gravity_tilt_fast.truth.json").read_text())
    ms = [read_measurement(f) for f in files[:3]]
    rp = Replay(model, ms)
    try:
        ev = Evaluator(rp, nf.pooled([nf.estimate(m) for m in ms]).sigma)
        base = lib.base_parameters(model)
        tilt = {c.name: c for c in lib.library(model)}["gravity_tilt"]
        parts = Parts([base, tilt])
        truth = np.concatenate([np.log([label["base"][p.name] for p in base.params]), label["values"]["gravity_tilt"]])
        est = over_all_episodes(ev, parts, truth, [0, 1, 2], 1)
        cor = bias_corrected_estimate(ev, est, BootstrapConfig(refits=2, iterations=1))
    finally:
        rp.close()
    rec = cor.bias_correction
    assert rec["dropped"] == [] and rec["refits_used"] == 2     # both refits' one step was taken
    boot = np.array(rec["boot_theta"])
    assert boot.shape == (2, 4) and rec["theta_uncorrected"] == est.theta.tolist()
    lo, hi = parts.bounds()
    applied = np.array(rec["applied"])
    # the shift subtracted where it exceeds 2 of its standard errors (s* / sqrt(2)), nowhere else
    z = np.abs(boot.mean(axis=0) - est.theta) / (boot.std(axis=0, ddof=1) / np.sqrt(2))
    free = ~np.array(rec["fixed_at_bound"])
    np.testing.assert_array_equal(applied, free & (z > 2.0))
    np.testing.assert_allclose(cor.theta[applied], np.clip(2 * est.theta - boot.mean(axis=0), lo, hi)[applied],
                               atol=1e-12)
    np.testing.assert_array_equal(cor.theta[~applied], est.theta[~applied])
    assert np.all(cor.interval[0] <= cor.theta) and np.all(cor.theta <= cor.interval[1])
    assert np.any(boot != est.theta)            # the copies' refits moved: they were fitted
