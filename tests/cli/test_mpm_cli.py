"""`crosshand sim run` / `sim params` smoke tests on a tiny scene built from the lab model (so the
compiled engine of the other tests is reused), and the CLI's clean error for a config typo."""
from pathlib import Path

import numpy as np

from crosshand.cli import main as cli
from crosshand.core.config import config_to_dict, save_config
from crosshand.sim.mpm.state import MPMState
from crosshand.sim.mpm.testing import LAB_N, lab_config

SCENE_EXTRA = {"bodies": [{"type": "box", "material": "plasticine", "center": [0.115, 0.115, 0.06],
                           "size": [0.03, 0.03, 0.03], "velocity": [0.0, 0.0, -0.5]}],
               "n_particles": LAB_N, "substeps_per_frame": 20, "frames": 3,
               "output": {"width": 160, "height": 120}}


def _scene_yaml(tmp_path: Path) -> Path:
    import yaml

    data = config_to_dict(lab_config())
    data.update(SCENE_EXTRA)
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def test_sim_run_writes_states_ply_frames_gif_and_config(tmp_path, ti_backend, capsys):
    cfg_path = _scene_yaml(tmp_path)
    out = tmp_path / "run"
    assert cli(["sim", "run", "--config", str(cfg_path), "--out", str(out), "--arch", "cpu", "--no-progress",
                "materials.plasticine.yield_stress=3000"]) == 0
    assert "particle-substeps/s" in capsys.readouterr().out
    for rel in ("config.yaml", "animation.gif", "states/frame_0000.npz", "states/frame_0003.npz",
                "ply/frame_0003_scene_00.ply", "frames/frame_0003.png"):
        assert (out / rel).is_file(), rel
    assert not list(out.rglob(".*tmp"))
    last = MPMState.load(out / "states" / "frame_0003.npz")
    assert last.substep == 60 and np.isclose(last.time, 60 * 2e-4)
    first = MPMState.load(out / "states" / "frame_0000.npz")
    # it fell: 0.5 m/s for 12 ms plus gravity, about 6.7 mm
    assert last.x[0, first.active[0], 2].mean() < first.x[0, first.active[0], 2].mean() - 0.005
    resolved = (out / "config.yaml").read_text()
    assert "yield_stress: 3000.0" in resolved
    from crosshand.sim.render import read_ply

    pts, attrs = read_ply(out / "ply" / "frame_0003_scene_00.ply")
    np.testing.assert_array_equal(pts, last.active_x(0))
    assert set(attrs) >= {"material", "Jp", "v"}


def test_sim_params_and_typo_error(tmp_path, capsys):
    cfg_path = _scene_yaml(tmp_path)
    assert cli(["sim", "params", "--config", str(cfg_path)]) == 0
    text = capsys.readouterr().out
    assert "plasticine.yield_stress = 5000.0 [Pa]" in text and "off {'traction': 0.0}" in text
    assert cli(["sim", "run", "--config", str(cfg_path), "materials.plasticine.yeild=1"]) == 1
    assert "yeild" in capsys.readouterr().err
