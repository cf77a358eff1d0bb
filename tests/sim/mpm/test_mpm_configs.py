"""Decoding a config needs no Taichi: every scene preset (configs/sim) and env preset (configs/envs)
decodes in a fresh interpreter that never imports taichi (materials and effects hand their hooks to
taichi only when a solver compiles them). The decoded scene's parameters come from the
declarations (units listed by `crosshand sim params`)."""
import json
import subprocess
import sys

from crosshand.core.paths import REPO_ROOT

DECODE_ALL = r"""
import glob, json, sys
from crosshand.sim.scene import load_scene_config
from crosshand.sim.envs.config import load_env_config
scenes = {f: sorted(load_scene_config(f).materials) for f in sorted(glob.glob("configs/sim/*.yaml"))}
envs = {f: type(load_env_config(f)).__name__ for f in sorted(glob.glob("configs/envs/*.yaml"))}
print(json.dumps({"scenes": scenes, "envs": envs, "taichi": "taichi" in sys.modules}))
"""


def test_every_preset_decodes_without_importing_taichi():
    out = subprocess.run([sys.executable, "-c", DECODE_ALL], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(report["scenes"]) == len(list((REPO_ROOT / "configs" / "sim").glob("*.yaml"))) >= 5
    assert len(report["envs"]) == len(list((REPO_ROOT / "configs" / "envs").glob("*.yaml")))
    assert report["taichi"] is False


def test_sim_params_lists_declared_units_without_taichi():
    code = ("import sys; from crosshand.cli import main; rc = main(['sim', 'params', '--config', "
            "'configs/sim/plasticine_drop.yaml']); print('TAICHI', 'taichi' in sys.modules); sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "TAICHI False" in out.stdout
    assert "yield_stress = " in out.stdout and "[Pa]" in out.stdout and "[m/s^2]" in out.stdout
