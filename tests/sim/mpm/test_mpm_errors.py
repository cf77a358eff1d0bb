"""Clear errors: an unstable dt (before anything is compiled), a CFL breach, a config typo, bad
parameter names/values. (NaN and out-of-domain detection: test_mpm_batch.py, on a batched run.)"""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError, StabilityError
from crosshand.sim.mpm.testing import LAB_N, lab_config


def test_unstable_dt_is_refused_naming_the_limit(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    with pytest.raises(StabilityError) as e:
        Solver(lab_config(dt=2e-3), batch=1, n_particles=8)
    msg = str(e.value)
    # plasticine: c = sqrt((lambda + 2 mu) / rho) = 13.4 m/s, dt_max = 0.5 * 0.01 / 13.4 = 3.7e-4 s
    assert "elastic wave-speed limit" in msg and "'plasticine'" in msg and "13.4 m/s" in msg
    assert "dt_max = 0.000373" in msg


def test_fluid_viscosity_limit(ti_backend):
    from crosshand.sim.materials import WeaklyCompressibleFluid
    from crosshand.sim.mpm.config import SolverConfig
    from crosshand.sim.mpm.solver import Solver

    # explicit viscosity: dt < rho dx^2 / (6 mu_v) = 1000 * 1e-4 / 6000 = 1.7e-5 s
    cfg = SolverConfig(dt=1e-4, materials={"honey": WeaklyCompressibleFluid(viscosity=1000.0)}, effects={})
    with pytest.raises(StabilityError, match=r"viscous diffusion limit .*'honey'.*dt_max = 1.667e-05"):
        Solver(cfg, 1, 8)


def test_cfl_breach_names_the_speed(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    s = Solver(lab_config(), batch=1, n_particles=LAB_N)
    st = s.empty_state()
    st.x[0, 0] = 0.1
    st.vol[0, 0] = 1e-6
    st.active[0, 0] = True
    st.v[0, 0] = (30.0, 0.0, 0.0)  # 30 m/s * 2e-4 s = 0.6 dx > 0.5
    with pytest.raises(StabilityError, match=r"CFL limit exceeded in scene 0 .* v_max = 30 m/s"):
        s.set_state(st)


def test_set_param_refuses_values_that_break_stability_and_bounds(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    s = Solver(lab_config(), batch=1, n_particles=LAB_N)
    with pytest.raises(StabilityError, match="plasticine"):
        s.set_param("plasticine.E", 1e8)
    assert s.get_param("plasticine.E")[0] == pytest.approx(2e5)  # reverted
    with pytest.raises(ConfigError, match=r"plasticine.nu .* must lie in"):
        s.set_param("plasticine.nu", 0.6)
    with pytest.raises(ConfigError, match="unknown parameter 'plastcine.E'"):
        s.set_param("plastcine.E", 1e5)
    with pytest.raises(ConfigError, match="expected shape"):
        s.set_param("plasticine.E", [1e5, 2e5])
    with pytest.raises(ConfigError, match="unknown effect 'dampning'"):
        s.set_active("dampning", False)


def test_config_typo_names_the_bad_key(tmp_path):
    from crosshand.sim.scene import load_scene_config

    p = tmp_path / "scene.yaml"
    p.write_text("materials:\n  plasticine: {type: von_mises, yeild_stress: 3000.0}\n")
    with pytest.raises(ConfigError, match="yeild_stress"):
        load_scene_config(p)
    with pytest.raises(ConfigError, match="von_misses"):
        load_scene_config(None, ["materials.plasticine.type=von_misses"])
    with pytest.raises(ConfigError, match="substeps_per_frmae"):
        load_scene_config(None, ["substeps_per_frmae=3"])
    with pytest.raises(ConfigError, match="mode"):
        load_scene_config(None, ["effects.walls.mode=bouncy"])
    with pytest.raises(ConfigError, match=r"bodies\[0\].material 'clay'"):
        load_scene_config(None, ["bodies=[{type: box, material: clay}]"])
    cfg = load_scene_config(None, ["materials.plasticine.yield_stress=3000", "effects.walls.mode=sticky"])
    assert cfg.materials["plasticine"].yield_stress == 3000.0 and cfg.effects["walls"].mode == "sticky"
    assert "gravity" in cfg.effects  # an override edits the default section, it does not replace it
