"""The material template (sim/materials/_template.py) is a working material: it passes the
contract, and stepped in a solver it satisfies the README's solver-level recipe, a block sagging
under its own weight. Both templates' numbered steps are the READMEs' steps."""
import re

import numpy as np
import pytest

from crosshand.core.paths import REPO_ROOT
from crosshand.sim.materials._template import NeoHookeanTemplate
from crosshand.sim.materials.contract import check_material_contract


def test_material_template_passes_the_contract(ti_backend):
    check_material_contract(NeoHookeanTemplate())


def _layer_compression(rho, g, E, base, z_bottom, z_top, H):
    """Linear elasticity, uniaxial stress sigma_zz = rho g (H - z) (a block on a frictionless floor is
    laterally free): displacement u(z) = -(rho g / E) (H z - z^2 / 2) above the base; the layers at
    z_bottom and z_top approach each other by u(z_bottom) - u(z_top)."""
    def u(z):
        z = z - base
        return -(rho * g / E) * (H * z - z * z / 2.0)
    return u(z_bottom) - u(z_top)


def test_sagging_block_recipe_holds(ti_backend):
    """The README recipe: compare the compression BETWEEN the top and bottom particle layers with the
    closed form (the top's drop alone is 3.5x the closed form here: the bottom layer sinks about a
    third of a cell into the floor's boundary layer). Two stiffnesses in one batched run, 2000
    substeps with drag 40/s to settle (the drag does not load a resting bulk). Measured on the
    16^3 contract grid (a 4 cm block = 4 cells, 8 particle layers): 1.12 and 1.09 of the closed
    form at base strains 7.8% and 3.9% (float32 on CPU and CUDA agree far below that); the excess
    is the neo-Hookean nonlinearity plus the 4-cell discretisation, so the window is [0.95, 1.15].
    A material with a modulus off by a factor 2 (or a missing factor 2 in the stress) fails."""
    from crosshand.sim.mpm.contract import (CONTRACT_GRAVITY, contract_config, moving_block_state, registered_effects,
                                            with_off_values)
    from crosshand.sim.mpm.solver import Solver

    cfg = contract_config(with_off_values(registered_effects()))
    st = moving_block_state(cfg, 2)
    st.v[:] = 0.0
    s = Solver(cfg, batch=2, n_particles=st.n_particles)
    for name in s.effects:
        s.set_active(name, name in (CONTRACT_GRAVITY, "damping", "boundary"))
    s.set_param("damping.rate", 40.0)
    s.set_param("boundary.friction", 0.0)  # frictionless: the block spreads freely (uniaxial stress)
    E = np.array([5e3, 1e4])
    s.set_param("jelly.E", E)
    s.set_state(st)
    s.step(2000)
    act = st.active[0]
    z0 = st.x[0, act, 2]
    bottom, top = np.isclose(z0, z0.min()), np.isclose(z0, z0.max())
    z = s.get_state().x[:, act, 2]
    measured = (z0[top].mean() - z0[bottom].mean()) - (z[:, top].mean(axis=1) - z[:, bottom].mean(axis=1))
    base = cfg.grid.lo[2] + cfg.grid.padding * cfg.grid.dx  # the floor face
    H = 0.04
    want = _layer_compression(1000.0, 9.81, E, base, z0.min(), z0.max(), H)
    ratio = measured / want
    assert np.all((ratio > 0.95) & (ratio < 1.15)), ratio
    top_drop = z0[top].mean() - z[:, top].mean(axis=1)
    assert np.all(top_drop > 2.5 * (1000.0 * 9.81 * H * H / (2 * E))), top_drop  # why the recipe measures layers
    # where that drop comes from: the block's bottom face (bottom layer - half a spacing) rests
    # 0.3-0.4 cells below the floor face (Boundary's documented wall layer; measured 0.39, 0.30)
    below = (base - (z[:, bottom].mean(axis=1) - cfg.grid.dx / 4)) / cfg.grid.dx
    assert np.all((below > 0.2) & (below < 0.5)), below


def _steps(text: str, pattern: str) -> dict[int, str]:
    return {int(m.group(1)): m.group(2).strip().lower() for m in re.finditer(pattern, text, re.M)}


@pytest.mark.parametrize("kind,template", [("materials", "_template.py"), ("effects", "_template.py")])
def test_template_steps_are_the_readme_steps(kind, template):
    """Every `# N. word ...` comment of a template names README step N ("N. **Word**")."""
    code = (REPO_ROOT / "sim" / kind / template).read_text()
    readme = (REPO_ROOT / "sim" / kind / "README.md").read_text()
    in_template = _steps(code, r"#\s+(\d)\.\s+(\w+)")
    in_readme = _steps(readme, r"^(\d)\.\s+\*\*(\w+)")
    assert set(in_readme) == {1, 2, 3, 4, 5}, in_readme
    assert set(in_template) and set(in_template) <= set(in_readme)
    for n, word in in_template.items():
        assert word == in_readme[n], f"{kind} template step {n} says {word!r}, README step {n} says {in_readme[n]!r}"
