"""A stored benchmark row's bias correction re-derived under the current rule from its stored
refits (diagnose.benchmark.rescore): the refit that returned the estimate exactly is dropped, the
shift subtracted only where resolved, the recovery recomputed; no Taichi."""
import copy

import numpy as np
import pytest

from crosshand.diagnose.benchmark.rescore import rescore_row
from crosshand.diagnose.model import load_model


@pytest.fixture(scope="module")
def model():
    return load_model("configs/diagnose/tiny.yaml")


def _row():
    theta = [10.7, 7.4, 16.0]
    boot = [[10.73, 7.42, 16.3], [10.731, 7.421, 15.7], list(theta), [10.729, 7.419, 16.1]]   # the third: refused
    return {"label": {"name": "damping_10x_s9", "hidden": [["damping", 10.0]], "outside": None,
                      "values": {"damping": 15.6}},
            "accepted": ["damping"], "error": None, "recovery": 0.5,
            "all_episodes": {"base": {}, "theta": [10.6775, 7.385, 15.95], "interval": [[0, 0, 0], [1, 1, 1]],
                             "se": [0.01, 0.005, 0.09], "episodes": list(range(9)),
                             "bias_correction": {"refits": 4, "theta_uncorrected": theta,
                                                 "interval_uncorrected": [[10.68, 7.39, 15.8], [10.72, 7.41, 16.2]],
                                                 "boot_theta": boot, "bias": [0.0225, 0.015, 0.025],
                                                 "fixed_at_bound": [False, False, False]}}}


def test_a_stored_row_is_rescored_from_its_refits(model):
    row = _row()
    assert rescore_row(row, model, commit="abc")
    a, bc = row["all_episodes"], row["all_episodes"]["bias_correction"]
    assert [d["refit"] for d in bc["dropped"]] == [2] and bc["refits_used"] == 3
    # E and the yield stress: shifts 0.030 and 0.020 of three refits that agree to 0.001 (applied);
    # damping: 0.033 against a spread of 0.31 (0.19 standard errors of a mean of three: left)
    assert bc["applied"] == [True, True, False]
    np.testing.assert_allclose(a["theta"], [10.67, 7.38, 16.0], atol=1e-12)
    assert a["base"]["plasticine.E"] == pytest.approx(np.exp(10.67), rel=1e-12)
    assert row["recovery"] == pytest.approx(0.4 / 15.6, rel=1e-12)
    # the interval of the parameter left as fitted holds its unmoved interval
    assert a["interval"][0][2] <= 15.8 and a["interval"][1][2] >= 16.2
    assert row["rescored"]["commit"] == "abc"
    before = copy.deepcopy(row)
    assert not rescore_row(row, model) and row == before          # made under the rule: left alone


def test_rows_without_a_correction_are_left_alone(model):
    row = _row()
    row["all_episodes"]["bias_correction"] = {"error": "ConfigError: a refill beyond the capacity", "refits": 4}
    assert not rescore_row(row, model)
    failed = {"label": {"name": "x"}, "error": "ValueError: boom", "all_episodes": None}
    assert not rescore_row(failed, model)


def test_a_row_whose_parameters_do_not_match_the_model_is_refused(model):
    row = _row()
    row["accepted"] = ["damping", "hardening"]
    with pytest.raises(ValueError, match="3 stored parameters"):
        rescore_row(row, model)


def test_the_figures_of_a_partial_run(tmp_path, capsys):
    import json

    from crosshand.diagnose.benchmark.rescore import main

    def null(name, accepted, commit, cost):
        # a null dataset's finished row as run._score_one writes it (no correction: nothing to rescore)
        return {"label": {"name": name, "hidden": [], "outside": None, "values": {}}, "answer": "no confident answer",
                "accepted": accepted, "top1": None, "top1_accepted": None, "correct_accepted": False,
                "error_fall": None, "true_ratio": None, "recovery": None, "localised": None, "cost_s": cost,
                "log": [], "error": None, "commit": commit}

    rows = {"null_a": null("null_a", [], "abc1234567", 10.0), "null_b": null("null_b", ["damping"], "def7654321", 20.0)}
    (tmp_path / "results.json").write_text(json.dumps(rows))
    assert main([str(tmp_path), "--figures"]) == 0
    lines = dict(x.split("=", 1) for x in capsys.readouterr().out.splitlines()[1:])
    assert lines["null_no_effect_accepted"] == "0.50 (1/2)"     # the one that accepted damping fails
    assert lines["rows"] == "2" and lines["commits"] == "{'abc1234': 1, 'def7654': 1}"
    assert lines["cost_seconds_per_dataset_median"].startswith("15 (10-20;")
