"""Out-of-tree plug-ins, as an outside author ships them: a package (built here in a temporary
folder, on sys.path with a dist-info that declares the `crosshand.materials` / `crosshand.effects`
entry points, which is what `pip install` leaves) adds a material and an effect by the READMEs
alone. Used from YAML, they load wherever a config is decoded: `crosshand sim params` (a fresh
interpreter, still without taichi), an env config, and in-process, where the plug-in material
passes the material contract and the plug-in effect the effect contract's declaration checks.
A plug-in that fails to import is named in the error."""
import importlib
import os
import subprocess
import sys
import textwrap

import pytest
import yaml

from crosshand.core.errors import ConfigError
from crosshand.core.paths import REPO_ROOT

PLUGIN = "crosshand_test_plugin"

MATERIAL_MODULE = '''
from dataclasses import dataclass

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import DENSITY_BOUNDS, E_BOUNDS, NU_BOUNDS, Material, lame, p_wave_speed
from crosshand.sim.params import param


@Material.register("plugin_clay")
@dataclass
class PluginClay(Material):
    """Compressible neo-Hookean (the README's example), shipped by a plug-in."""
    density: float = param(1200.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    E: float = param(4.0e4, "Pa", bounds=E_BOUNDS)
    nu: float = param(0.25, "-", bounds=NU_BOUNDS)
    DERIVED = ("mu", "la")

    def derive(self, values):
        mu, la = lame(values["E"], values["nu"])
        return {"mu": mu, "la": la}

    def wave_speed(self):
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    @ti.func
    def stress(self, F, Jp, b):
        J = F.determinant()
        I = ti.Matrix.identity(ti.f32, 3)
        return self.drv.mu[b] * (F @ F.transpose() - I) + self.drv.la[b] * ti.log(ti.max(J, 1e-6)) * I
'''

EFFECT_MODULE = '''
from dataclasses import dataclass

from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import param


@Effect.register("plugin_breeze")
@dataclass
class PluginBreeze(Effect):
    """A uniform body force per unit mass along +x, shipped by a plug-in."""
    accel: float = param(0.5, "m/s^2", bounds=(0.0, 100.0), off=0.0)

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        return v + ti.Vector([self.prm.accel[b] * dt, 0.0, 0.0])
'''


def _make_plugin(root, broken: bool = False):
    pkg = root / PLUGIN
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "clay.py").write_text(MATERIAL_MODULE if not broken else "raise ImportError('no clay today')\n")
    (pkg / "breeze.py").write_text(EFFECT_MODULE)
    info = root / f"{PLUGIN}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {PLUGIN}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(f"""\
        [crosshand.materials]
        plugin_clay = {PLUGIN}.clay

        [crosshand.effects]
        plugin_breeze = {PLUGIN}.breeze
        """))
    return root


def _scene_yaml(path):
    data = yaml.safe_load((REPO_ROOT / "configs" / "sim" / "elastic_drop.yaml").read_text())
    data["materials"] = {"jelly": {"type": "plugin_clay", "E": 3.0e4}}
    data["effects"]["breeze"] = {"type": "plugin_breeze", "accel": 1.5}
    data["frames"] = 2
    path.write_text(yaml.safe_dump(data))
    return path


def _env_yaml(path):
    data = yaml.safe_load((REPO_ROOT / "configs" / "envs" / "plasticine_tiny.yaml").read_text())
    data["material"] = {"type": "plugin_clay"}
    data["effects"] = {"breeze": {"type": "plugin_breeze"}}
    path.write_text(yaml.safe_dump(data))
    return path


def _run(code, plugin_root):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_root), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, env=env,
                          timeout=120)


def test_plugins_load_from_yaml_in_a_fresh_interpreter(tmp_path):
    root = _make_plugin(tmp_path / "site")
    scene, env = _scene_yaml(tmp_path / "scene.yaml"), _env_yaml(tmp_path / "env.yaml")
    code = (f"import sys; from crosshand.cli import main; rc = main(['sim', 'params', '--config', {str(scene)!r}]); "
            f"from crosshand.sim.envs.config import load_env_config; c = load_env_config({str(env)!r}); "
            "print('ENV', c.material.key, sorted(c.effects)); print('TAICHI', 'taichi' in sys.modules); sys.exit(rc)")
    out = _run(code, root)
    assert out.returncode == 0, out.stderr
    assert "material jelly (plugin_clay" in out.stdout and "jelly.E = 30000.0 [Pa]" in out.stdout
    assert "effect breeze (plugin_breeze" in out.stdout and "breeze.accel = 1.5 [m/s^2]" in out.stdout
    assert "ENV plugin_clay ['breeze']" in out.stdout and "TAICHI False" in out.stdout


def test_a_broken_plugin_is_named(tmp_path):
    root = _make_plugin(tmp_path / "site", broken=True)
    scene = _scene_yaml(tmp_path / "scene.yaml")
    out = _run(f"import sys; from crosshand.cli import main; sys.exit(main(['sim', 'params', '--config', {str(scene)!r}]))",
               root)
    assert out.returncode != 0
    assert "plug-in 'plugin_clay'" in out.stderr and "no clay today" in out.stderr


@pytest.fixture()
def installed_plugin(tmp_path):
    root = _make_plugin(tmp_path / "site")
    sys.path.insert(0, str(root))
    importlib.invalidate_caches()
    yield tmp_path
    sys.path.remove(str(root))
    from crosshand.sim.effects import EFFECTS
    from crosshand.sim.materials import MATERIALS

    MATERIALS._items.pop("plugin_clay", None)
    EFFECTS._items.pop("plugin_breeze", None)
    for name in [m for m in sys.modules if m.startswith(PLUGIN)]:
        del sys.modules[name]


def test_plugins_pass_the_contracts_in_process(ti_backend, installed_plugin):
    from crosshand.sim.materials.contract import check_material_contract
    from crosshand.sim.mpm.contract import check_declarations
    from crosshand.sim.scene import load_scene_config

    cfg = load_scene_config(_scene_yaml(installed_plugin / "scene.yaml"))
    clay, breeze = cfg.materials["jelly"], cfg.effects["breeze"]
    assert (clay.key, clay.E, breeze.key, breeze.accel) == ("plugin_clay", 3.0e4, "plugin_breeze", 1.5)
    check_material_contract(clay)
    check_declarations(clay)
    check_declarations(breeze)
    assert breeze.off_values() == {"accel": 0.0}
    with pytest.raises(ConfigError, match=r"PluginBreeze\.accel \[m/s\^2\] must lie in \[0\.0, 100\.0\], got 1000"):
        load_scene_config(_scene_yaml(installed_plugin / "scene.yaml"), ["effects.breeze.accel=1e3"])


@pytest.mark.slow
def test_plugin_scene_runs_in_the_solver(ti_backend, installed_plugin):
    """The plug-in scene steps: the breeze accelerates the falling block along +x at `accel`
    (momentum-weighted velocity, before it reaches a wall: x velocity = accel t exactly, float32)."""
    from crosshand.sim.mpm.solver import Solver
    from crosshand.sim.scene import build_state, load_scene_config

    cfg = load_scene_config(_scene_yaml(installed_plugin / "scene.yaml"))
    state = build_state(cfg)
    solver = Solver(cfg, batch=state.batch, n_particles=state.n_particles)
    solver.set_state(state)
    solver.step(100)
    m = solver.particle_mass()
    vx = float((m * solver.get_state().v[..., 0]).sum() / m.sum())
    assert vx == pytest.approx(1.5 * 100 * solver.dt, rel=1e-4)
