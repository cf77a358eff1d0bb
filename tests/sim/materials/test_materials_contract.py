"""Every registered material (plug-ins installed in the environment included) passes the contract
(sim/materials/contract.py); closed forms of each model: small-strain Hooke's law, the von Mises
yield surface (uniaxial convention), Drucker-Prager's cone and tip, the fluid's equation of state
and viscosity; the registry's errors and the parameter declarations."""
import re

import numpy as np
import pytest

from crosshand.core.errors import ConfigError, RegistryError
from crosshand.sim.materials import (MATERIALS, DruckerPrager, FixedCorotated, VonMises, WeaklyCompressibleFluid, lame,
                                     material_class)
from crosshand.sim.materials.contract import check_material_contract, evaluate_update, random_rotations, random_strains

SOLIDS = [FixedCorotated(E=1e5, nu=0.3), VonMises(E=2e5, nu=0.3, yield_stress=5e3, hardening=1e4),
          DruckerPrager(E=3.5e5, nu=0.3, friction_angle=30.0)]
FLUID = WeaklyCompressibleFluid(bulk_modulus=1e5, viscosity=0.5)


@pytest.mark.parametrize("key", MATERIALS.keys())
def test_every_registered_material_passes_the_contract(ti_backend, key):
    check_material_contract(MATERIALS.get(key).example())


def test_contract_with_non_default_parameters(ti_backend):
    for m in SOLIDS + [FLUID]:
        check_material_contract(m, n=16)


def test_copies_of_one_static_model_evaluate_each_with_its_own_parameters(ti_backend):
    """Evaluation copies of one class and static signature share one built model (one compile),
    re-bound to each copy's parameters: alternating copies, or a parameter changed on a copy after
    it was evaluated, must never see another parameter set (Hooke's law at 1e-4 strain: the stress
    scales with E to float32 round-off)."""
    from crosshand.sim.materials.contract import evaluation_copy

    F = np.diag([1.0 + 1e-4, 1.0, 1.0])[None]
    soft, stiff = evaluation_copy(FixedCorotated(E=1e5, nu=0.3)), evaluation_copy(FixedCorotated(E=4e5, nu=0.3))
    tau_soft = evaluate_update(soft, F)[2][0, 0, 0]
    for _ in range(2):
        assert evaluate_update(stiff, F)[2][0, 0, 0] == pytest.approx(4 * tau_soft, rel=1e-4)
        assert evaluate_update(soft, F)[2][0, 0, 0] == pytest.approx(tau_soft, rel=1e-6)
    soft.E = 2e5  # changed after its evaluation: the next one takes it over
    assert evaluate_update(soft, F)[2][0, 0, 0] == pytest.approx(2 * tau_soft, rel=1e-4)
    # the substep is the copy's too (von Mises' implicit rate term divides by it)
    vm = VonMises(E=2e5, nu=0.3, yield_stress=5e3, viscosity=500.0)
    F_y = np.diag(np.exp([0.1, -0.05, -0.05]))[None]  # far past yield in one step
    q = [evaluate_update(evaluation_copy(vm, dt=dt), F_y, Jp=np.zeros(1, np.float32))[2][0, 0, 0]
         for dt in (1e-4, 4e-4, 1e-4)]
    assert q[2] == pytest.approx(q[0], rel=1e-6) and abs(q[1] - q[0]) > 1e-2 * abs(q[0])
    with pytest.raises(ValueError, match="evaluation_copy"):
        evaluate_update(FixedCorotated(), F)


def _hooke(eps, E, nu):
    mu, la = lame(E, nu)
    return 2 * mu * eps + la * np.trace(eps, axis1=1, axis2=2)[:, None, None] * np.eye(3)


def test_small_strain_is_hookes_law(ti_backend):
    """All solids reduce to linear elasticity for a strain far below yield (1e-3; the error is
    O(strain) nonlinearity plus float32 round-off of F - R, both ~1e-3 relative)."""
    rng = np.random.default_rng(1)
    A = rng.normal(scale=1e-3, size=(16, 3, 3))
    eps = 0.5 * (A + A.transpose(0, 2, 1))
    eps_dp = eps - 3e-3 * np.eye(3)  # sand: compressed, inside the cone
    for m, e in ((SOLIDS[0], eps), (SOLIDS[1], eps), (SOLIDS[2], eps_dp)):
        mb = check_material_contract(m)
        _, _, tau = evaluate_update(mb, np.eye(3) + e)
        want = _hooke(e, m.E, m.nu)
        assert np.abs(tau - want).max() < 5e-3 * np.abs(want).max(), type(m).__name__


def test_von_mises_yield_surface_and_hardening(ti_backend):
    m = check_material_contract(SOLIDS[1])
    rng = np.random.default_rng(2)
    F = random_strains(256, rng, 0.2)
    Jp0 = rng.uniform(0, 0.1, 256).astype(np.float32)
    F1, Jp1, tau = evaluate_update(m, F, Jp=Jp0)
    dev = tau - np.trace(tau, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    norm = np.linalg.norm(dev, axis=(1, 2))
    limit = np.sqrt(2 / 3) * (5e3 + 1e4 * Jp1)
    yielded = Jp1 > Jp0 + 1e-7
    assert yielded.mean() > 0.5  # strains of 0.2 mostly yield
    assert np.all(norm <= limit * (1 + 1e-4))
    np.testing.assert_allclose(norm[yielded], limit[yielded], rtol=1e-3)  # on the surface when yielding
    # volume is not changed by the (deviatoric) return mapping
    np.testing.assert_allclose(np.linalg.det(F1), np.linalg.det(F), rtol=1e-4)
    # uniaxial convention: a stretch along x with lateral contraction chosen to keep the lateral
    # stress zero yields when |tau_xx| reaches sigma_y, not sqrt(2/3) sigma_y or sqrt(3/2) sigma_y
    E, nu = 2e5, 0.3
    for s in (0.5, 0.99, 1.01, 2.0):
        e_x = s * 5e3 / E  # Hencky strain of uniaxial stress s * sigma_y (elastic prediction)
        F_u = np.diag(np.exp([e_x, -nu * e_x, -nu * e_x]))[None]
        _, jp, t = evaluate_update(m, F_u, Jp=np.zeros(1, np.float32))
        if s < 1:
            assert jp[0] == 0 and t[0, 0, 0] == pytest.approx(s * 5e3, rel=1e-3) and abs(t[0, 1, 1]) < 1.0
        else:  # axisymmetric stress: the von Mises equivalent stress is |tau_xx - tau_yy| = sigma_y(eps_p)
            assert jp[0] > 0
            assert abs(t[0, 0, 0] - t[0, 1, 1]) == pytest.approx(5e3 + 1e4 * jp[0], rel=1e-3)



def _uniaxial_flow_stress(material, rate: float, dt: float, strain: float = 0.3) -> float:
    """Drive one material point by an isochoric uniaxial compression at axial rate `rate` [1/s]
    (F <- exp(dt L) F, L = diag(-r, r/2, r/2)) to `strain`; return |tau_xx - tau_yy| at the end."""
    from crosshand.sim.materials.contract import evaluation_copy

    m = evaluation_copy(material, dt=dt)
    step = np.diag(np.exp(dt * np.array([-rate, rate / 2, rate / 2])))[None].astype(np.float32)
    F, Jp = np.eye(3, dtype=np.float32)[None], np.zeros(1, np.float32)
    for _ in range(int(round(strain / (rate * dt)))):
        F, Jp, tau = evaluate_update(m, step @ F, Jp=Jp)
    return float(abs(tau[0, 0, 0] - tau[0, 1, 1]))


@pytest.mark.parametrize("rate,dt", [(2.0, 1e-4), (8.0, 1e-4), (8.0, 4e-4)])
def test_von_mises_rate_dependent_yield_plateaus_at_overstress(ti_backend, rate, dt):
    """Viscosity eta (off value 0): steady plastic flow at axial strain rate r plateaus at
    sigma_y + eta r, whatever the substep (the rate term is solved implicitly, not lagged)."""
    eta = 500.0
    base = VonMises(E=2e5, nu=0.3, yield_stress=5e3)
    viscous = VonMises(E=2e5, nu=0.3, yield_stress=5e3, viscosity=eta)
    assert _uniaxial_flow_stress(base, rate, dt) == pytest.approx(5e3, rel=2e-3)
    assert _uniaxial_flow_stress(viscous, rate, dt) == pytest.approx(5e3 + eta * rate, rel=5e-3)

def test_drucker_prager_cone_and_tip(ti_backend):
    m = check_material_contract(SOLIDS[2])
    # tension: sand carries none (cone tip: stress-free, F a pure rotation)
    R = random_rotations(8, np.random.default_rng(3))
    F_t = R @ np.diag([1.05, 1.02, 1.01])
    F1, _, tau = evaluate_update(m, F_t)
    assert np.abs(tau).max() < 1e-2 and np.abs(np.linalg.svd(F1)[1] - 1).max() < 1e-5
    # compression with large shear: projected onto the cone ||dev eps|| = -(3 la + 2 mu)/(2 mu) tr(eps) alpha
    mu, la = lame(3.5e5, 0.3)
    sphi = np.sin(np.radians(30.0))
    alpha = np.sqrt(2 / 3) * 2 * sphi / (3 - sphi)
    F_c = np.diag(np.exp([-0.01 + 0.05, -0.01 - 0.05, -0.01]))[None]
    F2, _, _ = evaluate_update(m, F_c)
    eps = np.log(np.linalg.svd(F2[0])[1])
    dev = eps - eps.mean()
    assert np.linalg.norm(dev) == pytest.approx(-(3 * la + 2 * mu) / (2 * mu) * eps.sum() * alpha, rel=1e-3)
    assert eps.sum() == pytest.approx(-0.03, rel=1e-4)  # volume untouched by the cone projection


def test_fluid_equation_of_state_and_viscosity(ti_backend):
    m = check_material_contract(FLUID)
    J = np.array([0.9, 1.0, 1.1])
    F = (J ** (1 / 3))[:, None, None] * np.eye(3)
    F = random_rotations(3, np.random.default_rng(4)) @ F  # any shear memory is discarded
    F1, _, tau = evaluate_update(m, F)
    np.testing.assert_allclose(np.linalg.det(F1), J, rtol=1e-5)
    np.testing.assert_allclose(tau, (1e5 * (J - 1))[:, None, None] * np.eye(3), atol=1e-2)
    C = np.array([[[0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])  # simple shear, rate 2 1/s
    _, _, tv = evaluate_update(m, np.eye(3)[None], C=C)
    assert tv[0, 0, 1] == pytest.approx(0.5 * 2.0, rel=1e-5) and abs(tv[0, 0, 0]) < 1e-6


def test_registry_errors_and_declared_parameters():
    from crosshand.sim.mpm.contract import check_declarations

    assert material_class("von_mises") is VonMises
    # the known list is the registry's, sorted (a newly registered material joins it: never hard-code it)
    known = ", ".join(sorted(MATERIALS.keys()))
    assert {"drucker_prager", "fixed_corotated", "fluid", "von_mises"} <= set(MATERIALS.keys())
    with pytest.raises(RegistryError, match=f"unknown material 'clay'; known materials: {re.escape(known)}$"):
        material_class("clay")
    with pytest.raises(ConfigError, match="nu"):
        VonMises(nu=0.5)
    # one declaration per parameter: PARAMS, UNITS, BOUNDS come from the field metadata
    assert VonMises.PARAMS == ("density", "E", "nu", "yield_stress", "hardening", "viscosity")
    assert VonMises.UNITS["viscosity"] == "Pa s" and VonMises.BOUNDS["nu"] == (-0.99, 0.499)
    for key in MATERIALS.keys():
        check_declarations(MATERIALS.get(key).example())


def test_unknown_material_type_in_yaml_lists_the_valid_names(tmp_path):
    from crosshand.sim.scene import load_scene_config
    from crosshand.core.paths import REPO_ROOT

    known = ", ".join(sorted(MATERIALS.keys()))
    with pytest.raises(ConfigError, match=r"materials\.jelly: unknown material 'von_mises2'; known materials: "
                                          + re.escape(known)):
        load_scene_config(REPO_ROOT / "configs" / "sim" / "elastic_drop.yaml", ["materials.jelly.type=von_mises2"])
    with pytest.raises(ConfigError, match=r"effects\.floor: unknown effect 'bondary'; known effects: .*boundary"):
        load_scene_config(REPO_ROOT / "configs" / "sim" / "elastic_drop.yaml", ["effects.floor.type=bondary"])


@pytest.mark.parametrize("phi", [20.0, 45.0])
def test_drucker_prager_yields_at_the_mohr_coulomb_ratio_in_triaxial_compression(ti_backend, phi):
    """The cone matches Mohr-Coulomb on the compression meridian at every friction angle: an axial
    compression with far too much shear is returned to q / p = 6 sin(phi) / (3 - sin(phi))
    (q = |tau_1 - tau_2|, p = -tr(tau) / 3), so a weak pile at high phi is not the point-wise law."""
    m = check_material_contract(DruckerPrager(E=3.5e5, nu=0.3, friction_angle=phi), n=4)
    a, b = 0.01, 0.05  # volumetric compression a per axis, shear b (outside the cone): axial -a - 2b, lateral -a + b
    F = np.diag(np.exp([-a - 2 * b, -a + b, -a + b]))[None]
    _, _, tau = evaluate_update(m, F)
    s = np.linalg.eigvalsh(tau[0])
    q, p = s[-1] - s[0], -s.sum() / 3
    sphi = np.sin(np.radians(phi))
    assert q / p == pytest.approx(6 * sphi / (3 - sphi), rel=2e-3)
