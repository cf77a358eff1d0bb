"""Jp at rest comes from the material wherever a state is built, and materials get per-particle
inputs through the documented contract.

* Von Mises' Jp is the accumulated plastic strain, 0 at rest: a state built by `assemble_state`,
  `Solver.empty_state()`, a scene (`build_state`) or the contract's block starts at 0, and with a
  large hardening modulus the material yields at sigma_y (a state started at Jp = 1 would yield only
  at sigma_y + hardening).
* A material reads its per-particle parameter (`particle_param`, rest value from
  `particle_init(x0)`) and its rest position x0 in `update_particle`: a hard skin over a soft core
  needs no side-channel effect.
* The Hencky return mapping sees the principal frame: a direction-dependent yield (soft along the
  rest x axis, 10x harder across it) overrides only `return_map_in_frame`, and stays objective.
"""
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.backend import ti
from crosshand.sim.materials import FixedCorotated, VonMises
from crosshand.sim.materials.contract import check_material_contract, evaluate_update, evaluation_copy, random_rotations
from crosshand.sim.materials.von_mises import SQRT_2_3
from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box

E, NU, SY, H = 2e5, 0.3, 5e3, 1e6  # hardening 200 x sigma_y: Jp = 1 would move yield to 1.005e6 Pa


def _uniaxial(s):
    """F of a uniaxial stress s * sigma_y along x (elastic prediction, lateral stress free)."""
    e_x = s * SY / E
    return np.diag(np.exp([e_x, -NU * e_x, -NU * e_x]))[None]


def _yields(material_built, jp, s):
    _, jp_new, _ = evaluate_update(material_built, _uniaxial(s), Jp=np.array([jp], np.float32))
    return bool(jp_new[0] > jp + 1e-9)


def test_every_state_builder_starts_von_mises_at_zero_plastic_strain(ti_backend):
    from crosshand.sim.mpm.config import SolverConfig
    from crosshand.sim.mpm.contract import moving_block_state
    from crosshand.sim.scene import BoxBody, SceneConfig, build_state

    vm = VonMises(E=E, nu=NU, yield_stress=SY, hardening=H)
    mats = {"jelly": FixedCorotated(), "clay": vm}
    x, vol = sample_box((0.1, 0.1, 0.1), (0.02, 0.02, 0.02), 0.005)
    scene = SceneConfig(materials=mats, effects={}, bodies=[BoxBody(material="clay", center=(0.16, 0.16, 0.12),
                                                                    size=(0.02, 0.02, 0.02))])
    built = {  # builder: (state, material id of the von Mises particles)
        "assemble_state": (assemble_state([[ParticleSet(x, vol, "clay"), ParticleSet(x, vol, "jelly")]], mats), 1),
        "scene build_state": (build_state(scene), 1),
        "contract block": (moving_block_state(SolverConfig(materials={"jelly": vm}), 1), 0),
    }
    for where, (st, vm_id) in built.items():
        clay = st.active & (st.material == vm_id)
        assert clay.any(), where
        assert np.all(st.Jp[clay] == 0.0), f"{where}: von Mises Jp must start at 0"
    st = built["assemble_state"][0]
    assert np.all(st.Jp[st.active & (st.material == 0)] == 1.0)  # fixed-corotated: unused, 1
    # the rest Jp of a built state: yields at sigma_y, not at sigma_y + hardening * Jp
    m = evaluation_copy(vm)
    jp0 = float(st.Jp[st.active & (st.material == 1)][0])
    assert not _yields(m, jp0, 0.99) and _yields(m, jp0, 1.01)
    assert not _yields(m, 1.0, 1.01)  # what Jp = 1 (the old default) did: no yield at 1.01 sigma_y
    # names without rest values are refused instead of defaulting to 1
    with pytest.raises(ConfigError, match="rest value of Jp for material 'clay'"):
        assemble_state([[ParticleSet(x, vol, "clay")]], ["clay"])


def test_empty_state_and_rest_jp_come_from_the_materials(ti_backend):
    from crosshand.sim.mpm.testing import LAB_N, lab_config
    from crosshand.sim.mpm.solver import Solver

    s = Solver(lab_config(), batch=1, n_particles=LAB_N)  # materials: elastic (0), plasticine (1)
    assert np.all(s.empty_state().Jp == 1.0)  # every slot starts as the first material
    np.testing.assert_array_equal(s.rest_jp([[0, 1, 1, 0]]), [[1.0, 0.0, 0.0, 1.0]])


@dataclass
class SkinnedClay(VonMises):
    """Von Mises whose yield stress is scaled per particle: sigma_y (1 + 9 q), q = particle_param,
    1 within `skin` of the rest position's top z, 0 below (a hard skin over a soft core)."""

    skin_top: float = 0.1    # [m] static: the body's top at rest
    skin: float = 0.005      # [m]
    PARTICLE_PARAM_MEANING: ClassVar[str] = "1 in the skin, 0 in the core"

    def particle_init(self, x0):
        jp, _ = super().particle_init(x0)
        return jp, (x0[:, 2] > self.skin_top - self.skin).astype(float)

    @ti.func
    def return_map_in_frame(self, eps, eps_p, U, V, b, p):
        mu = self.drv.mu[b]
        dev = eps - eps.sum() / 3.0
        dev_norm = dev.norm()
        scale = 1.0 + 9.0 * self.particles.particle_param[b, p]
        f = 2.0 * mu * dev_norm - SQRT_2_3 * scale * (self.prm.yield_stress[b] + self.prm.hardening[b] * eps_p)
        if f > 0.0 and dev_norm > 1e-12:
            dgamma = f * self.drv.return_scale[b]
            eps -= dgamma / dev_norm * dev
            eps_p += SQRT_2_3 * dgamma
        return eps, eps_p


@dataclass
class FibreClay(VonMises):
    """Direction-dependent yield: sigma_y where the principal direction of the largest deviatoric
    strain lies along the rest x axis, up to 10 sigma_y across it: sigma_y (1 + 9 (1 - w)) with
    w = V[0, k]^2, k that direction's column of the rest frame V of F = U diag(exp(eps)) V^T."""

    @ti.func
    def return_map_in_frame(self, eps, eps_p, U, V, b, p):
        mu = self.drv.mu[b]
        dev = eps - eps.sum() / 3.0
        dev_norm = dev.norm()
        best = ti.abs(dev[0])
        w = V[0, 0] * V[0, 0]
        for k in ti.static(range(1, 3)):
            if ti.abs(dev[k]) > best:
                best = ti.abs(dev[k])
                w = V[0, k] * V[0, k]
        sigma_y = (1.0 + 9.0 * (1.0 - w)) * (self.prm.yield_stress[b] + self.prm.hardening[b] * eps_p)
        f = 2.0 * mu * dev_norm - SQRT_2_3 * sigma_y
        if f > 0.0 and dev_norm > 1e-12:
            dgamma = f * self.drv.return_scale[b]
            eps -= dgamma / dev_norm * dev
            eps_p += SQRT_2_3 * dgamma
        return eps, eps_p


def test_a_per_particle_parameter_makes_a_hard_skin(ti_backend):
    clay = SkinnedClay(E=E, nu=NU, yield_stress=SY)
    x, vol = sample_box((0.1, 0.1, 0.09), (0.02, 0.02, 0.02), 0.005)  # top at 0.1 m
    st = assemble_state([[ParticleSet(x, vol, "clay")]], {"clay": clay})
    skin = st.particle_param[0, st.active[0]]
    assert set(np.unique(skin)) == {0.0, 1.0} and np.all(skin[x[:, 2] > 0.095] == 1.0)
    np.testing.assert_array_equal(st.x0, st.x)
    m = evaluation_copy(clay)
    F = np.repeat(_uniaxial(2.0), 2, axis=0)  # twice the core's yield stress, a fifth of the skin's
    _, jp, tau = evaluate_update(m, F, Jp=np.zeros(2, np.float32), particle_param=np.array([0.0, 1.0]))
    assert jp[0] > 0 and jp[1] == 0, jp
    assert abs(tau[0, 0, 0] - tau[0, 1, 1]) == pytest.approx(SY, rel=2e-3)
    # a ParticleSet's own param wins over the material's rule
    st2 = assemble_state([[ParticleSet(x, vol, "clay", param=0.5)]], {"clay": clay})
    assert np.all(st2.particle_param[0, st2.active[0]] == 0.5)


def test_the_return_map_sees_the_principal_frame(ti_backend):
    m = check_material_contract(FibreClay(E=E, nu=NU, yield_stress=SY), n=16)  # still objective
    along = _uniaxial(2.0)                                   # stretch along the rest x axis
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    across = Rz @ along @ Rz.T                               # the same stretch along rest y
    zero = np.zeros(1, np.float32)
    _, jp_along, _ = evaluate_update(m, along, Jp=zero)
    _, jp_across, _ = evaluate_update(m, across, Jp=zero)
    assert jp_along[0] > 0 and jp_across[0] == 0
    R = random_rotations(4, np.random.default_rng(7))       # world rotations do not matter
    _, jp_world, _ = evaluate_update(m, R @ along, Jp=np.zeros(4, np.float32))
    np.testing.assert_allclose(jp_world, jp_along[0], rtol=1e-4)
