"""Every candidate the diagnosis adds to a model is a no-op at its off value, and `add` writes a
model that simulates like the fitted parameters."""
from pathlib import Path

import numpy as np
import pytest

from crosshand.diagnose import library as lib
from crosshand.diagnose.model import load_model

MODEL = Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml"


def _run(cfg, positions, capsule_path, n_frames=4, substeps=10, overrides=None):
    from crosshand.sim.mpm.solver import Solver

    s = Solver(cfg, batch=1, n_particles=len(positions))
    st = s.empty_state()
    st.x[0] = positions
    st.vol[0] = 0.005 ** 3
    st.active[0] = True
    st.Jp[:] = 0.0
    s.set_state(st)
    for k, v in (overrides or {}).items():
        s.set_param(k, v)
    hand = s.effects["hand"]
    hand.set_pose(capsule_path[0][None, None], (1.0, 0.0, 0.0, 0.0))
    out = []
    for t in range(1, n_frames):
        hand.set_motion(capsule_path[t][None, None], np.array([[[1.0, 0.0, 0.0, 0.0]]]), substeps * cfg.dt)
        s.step(substeps)
        out.append(s.P.x.to_numpy()[0].copy())
    s.close()
    return np.stack(out)


def _scene():
    from crosshand.sim.effects.colliders.shapes import ShapeSpec

    g = np.arange(-0.0175, 0.018, 0.005)
    x = np.stack(np.meshgrid(g, g, np.arange(0.0025, 0.02, 0.005), indexing="ij"), -1).reshape(-1, 3)
    path = np.array([[0.0, 0.0, 0.04], [0.0, 0.0, 0.033], [0.004, 0.0, 0.028], [0.008, 0.0, 0.028]])
    shape = ShapeSpec(kind="capsule", name="finger", radius=0.006, half_length=0.01, mu=0.5,
                      position=tuple(path[0]))
    return x, path, shape


@pytest.mark.slow  # two engines compile: minutes on two shared CPU cores
def test_augmented_model_at_off_values_equals_the_model(ti_backend):
    import copy

    from crosshand.sim.effects.colliders.effect import Colliders

    model = load_model(MODEL)
    x, path, shape = _scene()
    plain = copy.deepcopy(model.solver)
    plain.effects["hand"] = Colliders(shapes=[shape])
    aug = lib.augmented_solver_config(model, {}, [shape])
    assert aug.effects["floor"].mode == "friction" and aug.effects["floor"].friction == 0.0
    assert {"damping", "adhesion", "hand_adhesion", "hand"} <= set(aug.effects)
    a = _run(plain, x, path)
    b = _run(aug, x, path)
    # the same float operations in the same order (v * (1 + 0), v * exp(0), a zero impulse): the
    # compiled kernels differ only by branches that change nothing, so the trajectories agree to
    # the last bit but for float contraction choices of the compiler; 1e-7 m is ~20 ulps of 5 cm
    assert np.allclose(a, b, rtol=0, atol=1e-7)
    # and a candidate away from its off value does change the motion (the comparison can fail)
    c = _run(aug, x, path, overrides={"floor.friction": 1.0, "damping.rate": 30.0})
    assert np.abs(c - a).max() > 1e-4
    # the hand's adhesion too: the finger presses, then slides off sideways dragging the bond
    d = _run(aug, x, path, overrides={"hand_adhesion.traction": 3000.0})
    assert np.abs(d - a).max() > 1e-4


def test_refined_model_is_the_same_world_discretised_finer():
    model = load_model(MODEL)
    fine = lib.refined_model(model, 0.5)
    g, h = model.solver.grid, fine.solver.grid
    assert h.dx == pytest.approx(g.dx / 2) and fine.solver.dt == pytest.approx(model.solver.dt / 2)
    assert np.allclose(np.array(h.res) * h.dx, np.array(g.res) * g.dx)          # the same extent
    assert h.lo == g.lo and h.padding * h.dx == pytest.approx(g.padding * g.dx)  # the same floor height
    assert fine.particle_spacing == pytest.approx(model.particle_spacing / 2)
    assert fine.capacity == 8 * model.capacity
    # the outermost particle centres lie half a spacing inside the body: half a coarse spacing
    # then, a quarter now, so the surface lies a quarter spacing less far beyond them
    assert fine.surface == pytest.approx(model.surface - model.particle_spacing / 4)
    from crosshand.core.errors import ConfigError

    with pytest.raises(ConfigError, match="1 / an integer"):
        lib.refined_model(model, 0.4)


def test_every_candidate_off_value_reproduces_the_configured_values():
    model = load_model(MODEL)
    values = lib.base_values(model.solver)
    for c in lib.library(model):
        over = c.apply(c.off.astype(float), {})
        for k, v in over.items():
            if k.startswith("observe."):
                assert np.all(np.asarray(v, float) == 0.0), k   # time offset, cloud offset, depth bias
            elif k == "gravity.direction":
                assert np.allclose(np.asarray(v) / np.linalg.norm(v), values[k])
            elif k == "hand.friction_scale":
                assert v == 1.0
            elif k == "floor.friction" and model.solver.effects["floor"].mode == "slip":
                assert v == 0.0           # a friction floor at mu = 0 is the slip floor
            elif k in values:
                assert np.isclose(float(v), float(values[k])), k
            else:  # an effect the model lacks: its off value is zero
                assert float(v) == 0.0, k


def test_add_writes_the_fitted_effect_into_the_model(tmp_path):
    from crosshand.core.config import save_config

    model = load_model(MODEL)
    new = lib.apply_to_model(model, {"damping.rate": 12.5, "floor.friction": 0.7, "plasticine.E": 6e4,
                                     "gravity.direction": [0.02, 0.0, -1.0], "observe.time_offset": 0.01,
                                     "hand.friction_scale": 2.0, "hand_adhesion.traction": 400.0})
    assert new.solver.effects["damping"].rate == 12.5
    assert new.solver.effects["floor"].mode == "friction" and new.solver.effects["floor"].friction == 0.7
    assert new.solver.materials["plasticine"].E == 6e4
    assert new.hand_friction == pytest.approx(2.0 * model.hand_friction)
    assert new.solver.effects["hand_adhesion"].traction == 400.0
    assert new.solver.effects["hand_adhesion"].colliders == "hand"
    assert "damping" not in model.solver.effects          # the input model is untouched
    save_config(new, tmp_path / "m.yaml")
    again = load_model(tmp_path / "m.yaml")
    assert again.solver.effects["damping"].rate == 12.5 and again.solver.effects["floor"].friction == 0.7
    # the written model lacks neither effect any more: they are no longer candidates
    names = {c.name for c in lib.library(again)}
    assert "damping" not in names and "floor_friction" not in names
    from crosshand.core.errors import ConfigError

    with pytest.raises(ConfigError, match="no such parameter"):
        lib.apply_to_model(model, {"plasticine.nonsense": 1.0})
