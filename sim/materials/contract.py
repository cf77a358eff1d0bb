"""Evaluate a material's kernel hooks from Python, and the checks every material must pass.

    m = evaluation_copy(material, dt=1e-4)
    out = evaluate_update(m, F_trial [n,3,3], C [n,3,3], Jp [n])   # -> F, Jp, tau (numpy)
    check_material_contract(material)     # raises AssertionError naming the broken property

The contract (what `tests/sim/materials/test_materials_*.py` asserts for every registered material, and what a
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

_MAX_INPUTS = 4096  # per-particle input slots of one evaluation
_EVALUATORS: dict[tuple, "_Evaluator"] = {}  # (material class, static signature) -> its evaluator


def _info(dt: float) -> ModelInfo:
    """The one-scene model materials are evaluated in (the grid is never used: no kernel here
    touches one)."""
    return ModelInfo(batch=1, dx=0.01, lo=(0.0, 0.0, 0.0), res=(8, 8, 8), padding=1, dt=float(dt))


def evaluation_copy(material: Any, name: str = "m", dt: float = 1e-4) -> Any:
    """A deep copy of a material config, to evaluate at substep dt (evaluate_update): the config
    stays plain (its parameters are loaded into the shared built model of its static signature at
    each evaluation, see _Evaluator), so a copy costs no Taichi field and no compile."""
    import copy

    m = copy.deepcopy(material)
    m.evaluation = (str(name), float(dt))  # not a dataclass field: the config encodes as before
    return m


class _Evaluator:
    """A built model of one material class and static signature, with the kernel that runs its
    `update_particle` on up to _MAX_INPUTS inputs.

    Taichi compiles a kernel for every field a Python call reads or writes (setting one parameter
    field, reading it back: about 0.1 s of CPU each under fast compile, whose C++ compile is most
    of it), so a material built once per copy costs ~2 s before its evaluation kernel compiles.
    Copies of one static signature (everything but the run-time parameters,
    ParamHost.static_signature: what the solver's engines share kernels by) instead share this
    model, re-bound to a copy's parameters (ParamHost.rebind, as the solver re-binds an engine)
    before that copy is evaluated."""

    def __init__(self, material: Any, ti: Any):
        import dataclasses
        from types import SimpleNamespace

        name, dt = material.evaluation
        mat = dataclasses.replace(material)  # a config of its own: the copy is never built
        mat.build(name, _info(dt))
        mat.bind_particles(SimpleNamespace(x0=ti.Vector.field(3, ti.f32, shape=(1, _MAX_INPUTS)),
                                           particle_param=ti.field(ti.f32, shape=(1, _MAX_INPUTS))))
        self.material = mat
        self.bound = (None, None)  # (weak reference to the copy it is bound to, what it was bound to)
        self.inputs_zero = False   # x0 and particle_param hold zeros only

        @ti.kernel
        def run(Fi: ti.types.ndarray(dtype=ti.math.mat3, ndim=1), Ci: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                Ji: ti.types.ndarray(dtype=ti.f32, ndim=1), Fo: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                Jo: ti.types.ndarray(dtype=ti.f32, ndim=1), To: ti.types.ndarray(dtype=ti.math.mat3, ndim=1)):
            for i in range(Fi.shape[0]):
                f, j, tau = mat.update_particle(Fi[i], Ci[i], Ji[i], 0, i)
                Fo[i] = f
                Jo[i] = j
                To[i] = tau

        self.run = run

    def bind(self, material: Any) -> None:
        """Take over the copy's parameters and substep (skipped while it is the copy last bound and
        nothing of it changed: a loop of evaluations of one copy re-binds once)."""
        import weakref

        values = (material.evaluation, tuple(np.asarray(getattr(material, p), np.float64).tobytes()
                                             for p in type(material).PARAMS))
        ref, bound_values = self.bound
        if ref is not None and ref() is material and bound_values == values:
            return
        self.material.rebind(material, _info(material.evaluation[1]))
        self.bound = (weakref.ref(material), values)

    def set_inputs(self, n: int, x0: np.ndarray | None, particle_param: np.ndarray | None) -> None:
        """The per-particle inputs of the first n slots (0 where not given)."""
        if x0 is None and particle_param is None and self.inputs_zero:
            return
        X0 = np.zeros((1, _MAX_INPUTS, 3), np.float32)
        Q = np.zeros((1, _MAX_INPUTS), np.float32)
        if x0 is not None:
            X0[0, :n] = np.asarray(x0, np.float32).reshape(n, 3)
        if particle_param is not None:
            Q[0, :n] = np.broadcast_to(np.asarray(particle_param, np.float32), (n,))
        self.material.particles.x0.from_numpy(X0)
        self.material.particles.particle_param.from_numpy(Q)
        self.inputs_zero = x0 is None and particle_param is None


def evaluate_update(material: Any, F: np.ndarray, C: np.ndarray | None = None,
                    Jp: np.ndarray | None = None, x0: np.ndarray | None = None,
                    particle_param: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run `material.update_particle(F_trial, C, Jp, b=0, p=i)` on n inputs i (what the solver
    calls) for an evaluation_copy of a material. x0 [n, 3] and particle_param [n] are the
    per-particle inputs (defaults: 0; at most 4096 inputs per call)."""
    from crosshand.sim import backend

    ti = backend.require()
    if not hasattr(material, "evaluation"):
        raise ValueError("evaluate_update takes an evaluation_copy of a material config "
                         "(crosshand.sim.materials.contract.evaluation_copy)")
    F = np.ascontiguousarray(F, np.float32).reshape(-1, 3, 3)
    n = len(F)
    C = np.zeros((n, 3, 3), np.float32) if C is None else np.ascontiguousarray(C, np.float32).reshape(n, 3, 3)
    Jp = np.full(n, type(material).INITIAL_JP, np.float32) if Jp is None else np.ascontiguousarray(Jp, np.float32)
    if n > _MAX_INPUTS:
        raise ValueError(f"evaluate_update takes at most {_MAX_INPUTS} inputs per call, got {n}")
    key = (type(material), material.static_signature())  # the class itself: a reloaded plug-in is another
    if key not in _EVALUATORS:
        _EVALUATORS[key] = _Evaluator(material, ti)
    ev = _EVALUATORS[key]
    ev.bind(material)
    ev.set_inputs(n, x0, particle_param)
    Fo = np.zeros_like(F)
    Jo = np.zeros_like(Jp)
    To = np.zeros_like(F)
    ev.run(F, C, Jp, Fo, Jo, To)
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
    """Assert the contract above for a material config. Returns its evaluation_copy."""
    rng = np.random.default_rng(seed)
    m = evaluation_copy(material)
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
