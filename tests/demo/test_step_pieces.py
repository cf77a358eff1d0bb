"""The demo steps' own logic, without running the tools: the configs they hand to generate,
train and plan, and the plain-language verdicts (which must say so when the story fails)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from crosshand.pipeline import data, diagnose, plan, train
from crosshand.pipeline.config import DemoConfig


def test_measured_config_replaces_the_prior_keeps_the_field_of_view_and_seals_labels_outside(tmp_path):
    from crosshand.core.config import read_yaml
    from crosshand.core.paths import REPO_ROOT

    cfg = DemoConfig()
    gen = data.measured_generate_config(cfg, tmp_path / "1_data")
    assert gen.domain.profile == "real" and gen.hands == ["human"] and gen.tasks == ["plasticine"]
    assert set(gen.domain.prior) == {"floor.friction"}          # only the hidden effect differs
    assert gen.domain.prior["floor.friction"].low == 0.8
    labels, root = Path(gen.domain.labels).resolve(), Path(gen.out).resolve()
    assert root not in labels.parents and labels != root                # labels never inside the data root
    preset = read_yaml(REPO_ROOT / "configs" / "data" / "real_standin.yaml")["domain"]["observe"]["cameras"]
    for cam, old in zip(gen.domain.observe.cameras, preset):
        assert cam.intrinsics.width == 160 and cam.intrinsics.height == 120
        # fx / width is the horizontal field of view: kept (exact: one multiply by a ratio of integers' floats)
        assert cam.intrinsics.fx / 160 == pytest.approx(old["intrinsics"]["fx"] / old["intrinsics"]["width"], rel=1e-12)
        assert cam.pose.eye == old["pose"]["eye"]
    assert gen.domain.observe.count == 200
    assert Path(gen.envs["plasticine"]["preset"]).is_file()


def test_robots_measured_domain_planner_and_diagnosis_model_share_one_scene(tmp_path):
    """The gap between the robots' simulator and the measured domain is the hidden effect alone:
    one env preset for the data, the measured domain and the planner, and the diagnosis model is
    that scene (same grid, substep, material, table) without the hidden effect."""
    from crosshand.core.config import read_yaml
    from crosshand.core.paths import REPO_ROOT
    from crosshand.sim.envs import load_env_config

    cfg = DemoConfig()
    sim = data.sim_generate_config(cfg, tmp_path)
    real = data.measured_generate_config(cfg, tmp_path)
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"x")
    planner = plan.plan_config(cfg, str(ckpt), tmp_path / "out")
    presets = {Path(p).resolve() for p in (sim.envs["plasticine"]["preset"], real.envs["plasticine"]["preset"], planner.env)}
    assert presets == {REPO_ROOT / cfg.env}
    env = load_env_config(str(REPO_ROOT / cfg.env), [])
    model = read_yaml(REPO_ROOT / DemoConfig().diagnose.model)["solver"]
    assert model["grid"]["dx"] == env.mpm.dx and model["dt"] == env.mpm.dt
    vm = model["materials"]["plasticine"]
    assert tuple(float(vm[k]) for k in ("E", "yield_stress", "nu")) == (env.material.E, env.material.yield_stress, env.material.nu)
    assert model["effects"]["floor"]["friction"] == env.floor_friction
    hidden_keys = {k.split(".")[0] for k in cfg.measured.hidden}
    assert hidden_keys <= set(model["effects"]) | set(model["materials"])   # the model has the knob, at its off value


def test_sim_config_takes_the_knobs(tmp_path):
    cfg = DemoConfig()
    cfg.sim.hands, cfg.sim.episodes = ["allegro"], 3
    gen = data.sim_generate_config(cfg, tmp_path / "1_data")
    assert gen.hands == ["allegro"] and gen.episodes == 3 and gen.domain.profile == "sim"
    assert gen.episode.steps_per_primitive == cfg.sim.steps_per_primitive
    assert Path(gen.out) == tmp_path / "1_data" / "sim"


def test_train_configs_differ_only_in_the_data(tmp_path):
    from crosshand.core.config import config_to_dict

    cfg = DemoConfig()
    co = train.train_config(cfg, tmp_path, tmp_path / "co", "cotrain")
    hu = train.train_config(cfg, tmp_path, tmp_path / "hu", "human_only")
    assert [s.domain for s in co.data.sources] == ["sim", "real"] and co.data.cotrain_ratio == 1.0
    assert [s.domain for s in hu.data.sources] == ["real"] and hu.data.cotrain_ratio is None
    a, b = config_to_dict(co), config_to_dict(hu)
    for d in (a, b):
        d.pop("run_dir")
        d["data"].pop("sources")
        d["data"].pop("cotrain_ratio")
    assert a == b                                    # the same budget and model for both
    assert co.optim.epochs == cfg.train.epochs and co.device == "cpu"


def test_plan_config_names_the_unseen_hand_and_the_checkpoint(tmp_path):
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"x")
    p = plan.plan_config(DemoConfig(), str(ckpt), tmp_path / "out")
    assert p.hand == "xhand" and p.dynamics == str(ckpt) and p.target.letter == "X"
    assert Path(p.env).is_file() and p.out == str(tmp_path / "out")


def _row(model, ci):
    return {"model": (model, ci), "nothing_moves": (1.0, 0.0), "follows_hand": (1.0, 0.0), "episodes": 2}


def test_training_verdict_says_when_co_training_does_not_win():
    win = train.compare_models({"cotrain": _row(0.004, 0.0005), "human_only": _row(0.006, 0.0005)}, 4)
    assert win.startswith("co-trained beats") and "do not overlap" in win
    close = train.compare_models({"cotrain": _row(0.004, 0.002), "human_only": _row(0.005, 0.002)}, 4)
    # a lower mean inside both intervals is not called a win
    assert close.startswith("co-trained and measured-only do not differ") and "not significant" in close
    lose = train.compare_models({"cotrain": _row(0.006, 0.0), "human_only": _row(0.004, math.nan)}, 4)
    assert lose.startswith("co-trained does not beat")
    assert "no measured-domain evaluation" in train.compare_models({"cotrain": {}, "human_only": {}}, 4)


def test_measured_row_reads_the_real_group_of_an_evaluation():
    metric = lambda m: {"mean": m, "ci95": m / 10}  # noqa: E731
    ev = {"groups": {"ability/sim": {"model": {"rollout4_chamfer": metric(9.0)}},
                     "human/real": {p: {"rollout4_chamfer": metric(v)} for p, v in
                                    (("model", 1.0), ("nothing_moves", 2.0), ("constant_velocity", 3.0),
                                     ("follows_hand", 4.0))}},
          "episodes_per_group": {"ability/sim": 5, "human/real": 2}}
    row = train.measured_row(ev, 4)
    assert row["model"] == (1.0, 0.1) and row["follows_hand"] == (4.0, 0.4) and row["episodes"] == 2


def test_diagnosis_is_scored_against_the_sealed_labels_only_by_the_hidden_key(tmp_path):
    for i, v in enumerate((1.0e5, 3.0e5)):
        (tmp_path / f"ep{i}.json").write_text(json.dumps({"labels": {"prior_draws": {"plasticine.hardening": v,
                                                                                     "gravity.direction": [0, 0, -1]}}}))
    truth = diagnose.hidden_truth(tmp_path)
    assert truth == {"plasticine.hardening": 2.0e5}     # vectors are not averaged into the truth
    ok, text = diagnose.score([{"candidate": "hardening", "parameters": {"plasticine.hardening": 1.9e5}}], truth)
    assert ok is True and "fitted 1.9e+05" in text and "recovered within 25%" in text
    ok, text = diagnose.score([{"candidate": "hardening", "parameters": {"plasticine.hardening": 1.0e5}}], truth)
    assert ok is True and "NOT recovered (plasticine.hardening 50% off)" in text   # named, the value wrong
    bad, text = diagnose.score([{"candidate": "floor_friction", "parameters": {"floor.friction": 0.9}}], truth)
    assert bad is False and "NOT named" in text and "floor_friction" in text
    none, text = diagnose.score([], truth)
    assert none is False and "accepted: nothing" in text
    assert diagnose.score([], {})[0] is None


def test_a_one_sided_answer_is_scored_by_its_interval_not_its_point():
    """A fit at its range's end with a flat loss there answers "mu >= a": the point value is where the
    range ended, so the check is whether the hidden mean lies in [a, inf) (or (-inf, b] for an upper
    bound), not whether the range's end happens to lie within 25 % of it."""
    def lower(a):
        return [{"candidate": "floor_friction", "parameters": {"floor.friction": 1.2},
                 "interval": [[a], [1.2024]], "one_sided": ["lower bound"]}]

    # hidden 2.0: the point 1.2 is 40 % off, but 2.0 >= 0.884: recovered
    ok, text = diagnose.score(lower(0.884), {"floor.friction": 2.0})
    assert ok is True and "recovered inside its one-sided interval" in text and "floor.friction >= 0.884" in text
    assert diagnose.interval_misses(lower(0.884), {"floor.friction": 2.0}) == []   # open above
    # hidden 1.0: the point is 20 % off (the old check passed it), but 1.0 < 1.1: NOT recovered
    ok, text = diagnose.score(lower(1.1), {"floor.friction": 1.0})
    assert ok is True and "NOT recovered (floor.friction hidden 1 outside >= 1.1)" in text
    assert len(diagnose.interval_misses(lower(1.1), {"floor.friction": 1.0})) == 1
    # an upper bound at the range's low end: mu <= 0.05, hidden 0.03 (the point 0.01 is 67 % off)
    upper = [{"candidate": "damping", "parameters": {"damping.rate": 0.01}, "interval": [[0.0], [0.05]],
              "one_sided": ["upper bound"]}]
    ok, text = diagnose.score(upper, {"damping.rate": 0.03})
    assert ok is True and "recovered inside its one-sided interval" in text and "damping.rate <= 0.05" in text
    ok, text = diagnose.score(upper, {"damping.rate": 0.08})
    assert "NOT recovered" in text
    # a two-sided answer beside it is still judged by its point
    both = lower(0.884) + [{"candidate": "hardening", "parameters": {"plasticine.hardening": 1.0e5},
                            "interval": [[0.9e5], [1.1e5]], "one_sided": [None]}]
    ok, text = diagnose.score(both, {"floor.friction": 2.0, "plasticine.hardening": 2.0e5})
    assert "NOT recovered (plasticine.hardening 50% off)" in text


def test_diagnosis_verdict_does_not_credit_a_base_refit_to_an_effect():
    none = diagnose.verdict(2.3e-3, 2.2e-3, [], "x")
    assert none.startswith("no effect accepted") and "falls" not in none
    assert diagnose.verdict(2.3e-3, 1.5e-3, [{"candidate": "hardening"}], "x").startswith("hardening added: the error falls")
    assert "does NOT fall" in diagnose.verdict(2.3e-3, 2.4e-3, [{"candidate": "damping"}], "x")


def test_the_paired_difference_uses_only_episodes_both_models_scored():
    from scipy import stats

    def ev(values):
        eps = [{"episode": f"/x/{k}.h5", "domain": "real", "values": {"model": {"rollout4_chamfer": v}}}
               for k, v in values.items()]
        return {"episodes": eps + [{"episode": "/x/sim.h5", "domain": "sim",
                                    "values": {"model": {"rollout4_chamfer": 1.0}}}]}
    co = train.per_episode(ev({"a": 0.004, "b": 0.006, "c": 0.005, "only_co": 0.1}), 4)
    hu = train.per_episode(ev({"a": 0.005, "b": 0.008, "c": 0.0065}), 4)
    assert set(co) == {"a.h5", "b.h5", "c.h5", "only_co.h5"} and "sim.h5" not in co
    m, hw, n = train.paired_difference(co, hu)
    # per episode -0.001, -0.002, -0.0015 (the unmatched one is left out)
    assert n == 3 and m == pytest.approx(-0.0015, abs=1e-15)
    # closed form: t(0.975, 2) * s / sqrt(3), s = 0.0005 (the sample std of d)
    assert hw == pytest.approx(stats.t.ppf(0.975, 2) * 0.0005 / 3 ** 0.5, rel=1e-9)
    assert "significant: the interval excludes zero" in train.paired_sentence((m, hw, n), 4)
    assert "not significant" in train.paired_sentence((-0.001, 0.002, 3), 4)
    assert "no interval" in train.paired_sentence(train.paired_difference({"a": 1.0}, {"a": 2.0}), 4)
    assert "no held-out" in train.paired_sentence(train.paired_difference({}, hu), 4)



def test_a_hidden_value_outside_the_fits_interval_is_said():
    truth = {"floor.friction": 1.0}
    acc = [{"candidate": "floor_friction", "parameters": {"floor.friction": 0.11}, "interval": [[0.08], [0.14]]}]
    assert diagnose.interval_misses(acc, truth) == ["floor.friction hidden 1, interval [0.08, 0.14]"]
    acc[0]["interval"] = [[0.7], [1.3]]
    assert diagnose.interval_misses(acc, truth) == []
    two = [{"candidate": "gravity_tilt", "parameters": {"a": 0.0, "b": 0.0}, "interval": [[0, 0], [1, 1]]}]
    assert diagnose.interval_misses(two, {"a": 5.0}) == []          # vector candidates are not judged here


def test_the_target_floor_is_below_the_unpressed_slab_for_the_demo_letter():
    """The demo's letter (12 mm strokes, 1.5 cm deep, 100 points): two samplings of it lie closer
    than the letter and the unpressed slab (measured 7.4 vs 8.2 mm), so a plan has room to lower
    the Chamfer; Table I's 8 mm / 1 cm letter at 50 points has none (the slab is as close as a
    second sampling, 9.65 vs 10.24 mm)."""
    from crosshand.core.config import load_config
    from crosshand.core.paths import REPO_ROOT
    from crosshand.pipeline.config import load_demo_config

    cfg = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), [])
    same, flat = plan.target_floor(plan.plan_config(cfg, "simulator", Path("unused")).target)
    assert same < flat - 0.5e-3, (same, flat)
    from crosshand.plan.closed_loop import PlanRunConfig

    toy = load_config(PlanRunConfig, REPO_ROOT / "configs" / "plan" / "tiny.yaml", [])
    same, flat = plan.target_floor(toy.target)
    assert flat < same, (same, flat)


def _step(k, before, predicted, seen, held):
    return {"step": k, "cost_before": before, "predicted_cost": predicted, "cd": seen, "held": held,
            "plan": [{"name": "press", "params": {}}], "executed": 1}


def test_replan_lines_show_what_the_hold_rule_trusted_and_what_came_of_it():
    steps = [{"step": 0, "cd": 0.00847}, _step(1, 0.00847, 0.00820, 0.00951, False),
             _step(2, 0.00951, 0.00960, 0.00951, True)]
    lines = plan.replan_lines(steps)
    assert lines == ["replan 1: predicted 8.20 from 8.47: executed press, observed 9.51 (prediction off by +1.31)",
                     "replan 2: predicted 9.60 from 9.51: held (no predicted gain), stays 9.51"]
    note = plan.no_gain_note(0.00847, (0.00707, 0.00769), {"cotrain": steps})
    # the letter's worth: 7.69 - 7.07; the start against the slab: 8.47 - 7.69; the one press: 0.27 vs -1.04
    assert "worth only 0.62 mm" in note and "+0.78 mm from the unpressed" in note
    assert "predicted to gain 0.27 mm and gained -1.04 mm" in note
    held = plan.no_gain_note(0.00847, (0.00707, 0.00769), {"cotrain": steps[:1] + steps[2:]})
    assert "Every replan held" in held and "predicted to gain" not in held


def test_horizon_room_bounds_the_gain_by_the_motion_and_the_noise_floor():
    rows = {"cotrain": _row(0.0057, 0.0002), "human_only": {}}
    rows["cotrain"]["nothing_moves"] = (0.0056, 0.0004)
    text = train.horizon_room({"motion": 6.75, "step": 0.6, "noise": 4.0}, 4, rows, 200, 400)
    # 4 x 0.6 mm = 2.4 mm against 4.0 mm: 0.60; nothing-moves 5.6 mm leaves at most 1.6 mm
    assert "at most 2.40 mm" in text and "signal / noise at this horizon 0.60" in text
    assert "the models see 200 of them" in text and "gains at most 1.60 mm" in text
    assert "see" not in train.horizon_room({"motion": 1.0, "step": 0.1, "noise": 1.0}, 2, {}, 0, 400)
    assert train.horizon_room(None, 4, rows, 200, 400) == "" and train.horizon_room({"noise": 0.0}, 4, rows, 0, 1) == ""


def test_the_best_rejected_candidate_names_its_failed_gate():
    log = [{"candidate": "floor_friction", "accepted": False, "held_out_gain": 0.69, "at_bound": True,
            "gates": {"held_out_gain": True, "identifiable": False}, "parameters": {"floor.friction": 1.2},
            "interval": [[-0.63], [3.03]], "held_out_loss_before": 22.58, "held_out_loss": 6.98},
           {"candidate": "depth_bias", "accepted": False, "held_out_gain": 0.03, "gates": {"held_out_gain": False},
            "parameters": {"observe.depth_bias": 0.008}, "held_out_loss_before": 22.58, "held_out_loss": 22.01},
           {"candidate": "damping", "accepted": False, "reason": "not shortlisted", "gates": {}}]
    text = diagnose.nearest_rejected(log)
    assert text == ("floor_friction (floor.friction = 1.2, at its bound): held-out loss 22.58 -> 6.98, failed the "
                    "identifiable gate(s) (its interval [-0.63, 3.03])")
    assert diagnose.nearest_rejected(log[1:]).startswith("depth_bias (observe.depth_bias = 0.008): held-out loss 22.58 -> 22.01")
    assert diagnose.nearest_rejected(log[2:]) == "" and diagnose.nearest_rejected([]) == ""


def test_measured_data_use_one_fixed_key_unless_told_otherwise(tmp_path):
    """The hidden draws and sensor noise come from the labels' key: the demo fixes it, so two runs
    (or two machines) measure the same data; "" leaves generate to draw a fresh one; a malformed
    key is a one-line error before any work."""
    from crosshand.core.errors import ConfigError
    from crosshand.pipeline.config import DEMO_SECRET
    from crosshand.sim.generate.sealed import resolve_secret

    a = data.measured_generate_config(DemoConfig(), tmp_path / "a").domain.secret
    b = data.measured_generate_config(DemoConfig(), tmp_path / "b").domain.secret
    assert a == b == DEMO_SECRET
    assert resolve_secret(tmp_path / "labels", a) == (DEMO_SECRET, True)    # accepted by generate as given
    fresh = DemoConfig()
    fresh.measured.secret = ""
    fresh.validate()
    assert data.measured_generate_config(fresh, tmp_path / "c").domain.secret == ""
    bad = DemoConfig()
    bad.measured.secret = "not hex"
    with pytest.raises(ConfigError, match="measured.secret"):
        bad.validate()


def test_the_planner_presses_on_the_measured_worlds_table_and_nothing_else_differs(tmp_path):
    """plan.table_friction: the demo's planner runs the story's scene with the table's grip of the
    measured world (the centre of the hidden friction's draw), applied after the plan preset's own
    env overrides; every other env field is the scene's."""
    from crosshand.core.config import config_to_dict
    from crosshand.core.paths import REPO_ROOT
    from crosshand.pipeline.config import load_demo_config
    from crosshand.sim.envs import load_env_config

    cfg = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), [])
    spec = cfg.measured.hidden["floor.friction"]
    assert cfg.plan.table_friction == (spec.low + spec.high) / 2
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"x")
    planner = plan.plan_config(cfg, str(ckpt), tmp_path / "out")
    world = load_env_config(planner.env, [f"hand={planner.hand}", *planner.env_overrides])
    scene = load_env_config(str(REPO_ROOT / cfg.env), [f"hand={planner.hand}"])
    assert scene.floor_friction == 0.0 and world.floor_friction == cfg.plan.table_friction
    a, b = config_to_dict(world), config_to_dict(scene)
    a.pop("floor_friction"), b.pop("floor_friction")
    assert a == b
    cfg.plan.table_friction = None                      # null: the scene's own table
    assert plan.plan_config(cfg, str(ckpt), tmp_path / "out").env_overrides == planner.env_overrides[:-1]
