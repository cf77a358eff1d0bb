"""Evaluate a material's kernel hooks from Python, and the checks every material must pass.

    out = evaluate_update(material, F_trial [n,3,3], C [n,3,3], Jp [n])   # -> F, Jp, tau (numpy)
    check_material_contract(material)     # raises AssertionError naming the broken property

The contract (what `tests/test_materials_*.py` asserts for every registered material, and what a
new material must pass):
  rest          F = I, Jp = INITIAL_JP  ->  tau = 0 and F unchanged
  symmetry      tau = tau^T
  objectivity   F -> R F gives tau -> R tau R^T and the same F_new^T F_new (any rotation R)
  idempotence   updating an already updated state changes nothing more (the return mapping lands
                on or inside the yield surface)
  wave speed    wave_speed() > 0 and finite
"""
# (no "from __future__ import annotations": the kernel below needs real annotations)

from typing import Any

import numpy as np

from crosshand.sim.params import ModelInfo

_KERNELS: dict[int, Any] = {}
_MAX_INPUTS = 4096  # per-particle input slots of one evaluation


def built_copy(material: Any, name: str = "m", dt: float = 1e-4) -> Any:
    """A built (per-scene fields, B = 1) deep copy of a material config, for evaluation at substep dt."""
    import copy

    m = copy.deepcopy(material)
    m.build(name, ModelInfo(batch=1, dx=0.01, lo=(0.0, 0.0, 0.0), res=(8, 8, 8), padding=1, dt=float(dt)))
    return m


def evaluate_update(material: Any, F: np.ndarray, C: np.ndarray | None = None,
                    Jp: np.ndarray | None = None, x0: np.ndarray | None = None,
                    particle_param: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run `material.update_particle(F_trial, C, Jp, b=0, p=i)` on n inputs i (what the solver
    calls); material must be built (built_copy). x0 [n, 3] and particle_param [n] are the
    per-particle inputs (defaults: 0; at most 4096 inputs per call)."""
    from types import SimpleNamespace

    from crosshand.sim import backend

    ti = backend.require()
    F = np.ascontiguousarray(F, np.float32).reshape(-1, 3, 3)
    n = len(F)
    C = np.zeros((n, 3, 3), np.float32) if C is None else np.ascontiguousarray(C, np.float32).reshape(n, 3, 3)
    Jp = np.full(n, type(material).INITIAL_JP, np.float32) if Jp is None else np.ascontiguousarray(Jp, np.float32)
    if n > _MAX_INPUTS:
        raise ValueError(f"evaluate_update takes at most {_MAX_INPUTS} inputs per call, got {n}")
    key = id(material)
    if key not in _KERNELS:
        mat = material
        mat.bind_particles(SimpleNamespace(x0=ti.Vector.field(3, ti.f32, shape=(1, _MAX_INPUTS)),
                                           particle_param=ti.field(ti.f32, shape=(1, _MAX_INPUTS))))

        @ti.kernel
        def run(Fi: ti.types.ndarray(dtype=ti.math.mat3, ndim=1), Ci: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                Ji: ti.types.ndarray(dtype=ti.f32, ndim=1), Fo: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                Jo: ti.types.ndarray(dtype=ti.f32, ndim=1), To: ti.types.ndarray(dtype=ti.math.mat3, ndim=1)):
            for i in range(Fi.shape[0]):
                f, j, tau = mat.update_particle(Fi[i], Ci[i], Ji[i], 0, i)
                Fo[i] = f
                Jo[i] = j
                To[i] = tau

        _KERNELS[key] = (material, run)  # keep the material alive with its kernel
    run = _KERNELS[key][1]
    X0 = np.zeros((1, _MAX_INPUTS, 3), np.float32)
    Q = np.zeros((1, _MAX_INPUTS), np.float32)
    if x0 is not None:
        X0[0, :n] = np.asarray(x0, np.float32).reshape(n, 3)
    if particle_param is not None:
        Q[0, :n] = np.broadcast_to(np.asarray(particle_param, np.float32), (n,))
    material.particles.x0.from_numpy(X0)
    material.particles.particle_param.from_numpy(Q)
    Fo = np.zeros_like(F)
    Jo = np.zeros_like(Jp)
    To = np.zeros_like(F)
    run(F, C, Jp, Fo, Jo, To)
    return Fo, Jo, To


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def random_strains(n: int, rng: np.random.Generator, scale: float = 0.1) -> np.ndarray:
    """Deformation gradients R (I + scale * random symmetric) with positive stretches."""
    A = rng.normal(scale=scale, size=(n, 3, 3))
    S = np.eye(3) + 0.5 * (A + A.transpose(0, 2, 1))
    return random_rotations(n, rng) @ S


def check_material_contract(material: Any, n: int = 64, seed: int = 0, strain: float = 0.1) -> Any:
    """Assert the contract above for a material config (built here). Returns the built copy."""
    rng = np.random.default_rng(seed)
    m = built_copy(material)
    c = np.atleast_1d(m.wave_speed())
    assert np.all(np.isfinite(c)) and np.all(c > 0), f"{m.key}: wave_speed() must be positive, got {c}"
    eye = np.broadcast_to(np.eye(3), (4, 3, 3))
    F0, _, tau0 = evaluate_update(m, eye)
    scale = float(np.max(m.param_table().get("E", m.param_table().get("bulk_modulus", np.array([1.0])))))
    assert np.abs(tau0).max() <= 1e-5 * scale, f"{m.key}: stress at rest must vanish, got {tau0[0]}"
    assert np.abs(F0 - eye).max() < 1e-6, f"{m.key}: F = I must stay I, got {F0[0]}"

    F = random_strains(n, rng, strain)
    F1, J1, tau = evaluate_update(m, F)
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(F1)), f"{m.key}: non-finite output"
    tol = 2e-5 * max(np.abs(tau).max(), 1e-30)
    assert np.abs(tau - tau.transpose(0, 2, 1)).max() <= tol, f"{m.key}: tau must be symmetric"

    R = random_rotations(n, rng)
    F2, J2, tau2 = evaluate_update(m, R @ F)
    assert np.abs(tau2 - R @ tau @ R.transpose(0, 2, 1)).max() <= 1e-4 * np.abs(tau).max() + 1e-6, \
        f"{m.key}: not objective: tau(R F) != R tau(F) R^T"
    # the right Cauchy-Green tensor of the updated F must not see the rotation (a fluid, which resets
    # F to J^(1/3) I, passes as well as a solid with F_new(R F) = R F_new(F))
    CG1, CG2 = F1.transpose(0, 2, 1) @ F1, F2.transpose(0, 2, 1) @ F2
    assert np.abs(CG2 - CG1).max() <= 2e-4, f"{m.key}: not objective: F_new(R F)^T F_new(R F) != F_new^T F_new"
    assert np.abs(J2 - J1).max() <= 1e-4 * max(1.0, np.abs(J1).max()), f"{m.key}: Jp depends on a rotation"

    F3, J3, tau3 = evaluate_update(m, F1, Jp=J1)
    assert np.abs(F3 - F1).max() <= 2e-4, f"{m.key}: return mapping not idempotent (F moved again)"
    assert np.abs(tau3 - tau).max() <= 1e-3 * np.abs(tau).max() + 1e-6, f"{m.key}: stress changed on re-projection"
    return m
