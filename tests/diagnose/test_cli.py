"""The diagnose verb's bad inputs give one clear line (a CrosshandError), nothing half-written."""
import json
from pathlib import Path

import pytest

from crosshand.core.errors import ConfigError

MODEL = Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml"


def _main(argv):
    from crosshand.commands import diagnose

    return diagnose.main(argv)


def test_missing_model_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        _main(["compare", "--model", str(tmp_path / "none.yaml"), "--data", str(tmp_path)])


def test_checkpoint_model_is_refused_with_the_reason(tmp_path):
    from crosshand.diagnose.session import load

    with pytest.raises(ConfigError, match="threeway --world-model"):
        load(str(tmp_path / "wm.pt"), [str(tmp_path)])


def test_no_episodes(tmp_path):
    from crosshand.diagnose.session import load

    with pytest.raises(ConfigError, match="no episode files"):
        load(str(MODEL), [str(tmp_path)])


def test_add_with_a_bad_attribution_file(tmp_path):
    bad = tmp_path / "a.json"
    bad.write_text(json.dumps({"answer": "x"}))
    out = tmp_path / "m.yaml"
    with pytest.raises(ConfigError, match="not an attribution"):
        _main(["add", "--model", str(MODEL), "--attribution", str(bad), "--out", str(out)])
    assert not out.exists()


def test_add_writes_the_fitted_model(tmp_path):
    from crosshand.diagnose.model import load_model

    att = tmp_path / "a.json"
    att.write_text(json.dumps({"accepted": [{"candidate": "damping"}],
                               "final_overrides": {"damping.rate": 7.0, "plasticine.E": 4.5e4}}))
    out = tmp_path / "m.yaml"
    assert _main(["add", "--model", str(MODEL), "--attribution", str(att), "--out", str(out)]) == 0
    m = load_model(out)
    assert m.solver.effects["damping"].rate == 7.0 and m.solver.materials["plasticine"].E == 4.5e4


def test_model_without_floor_is_refused(tmp_path):
    from crosshand.diagnose.model import load_model

    p = tmp_path / "m.yaml"
    p.write_text("solver:\n  effects:\n    gravity: {type: gravity}\n")
    with pytest.raises(ConfigError, match="floor"):
        load_model(p)
