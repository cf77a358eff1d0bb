"""The effect library as the diagnosis sees it: every candidate, its parameters, off values, bounds.

A candidate maps a parameter vector theta (its own coordinates, natural units) to solver
parameters `'<instance>.<param>' -> value` (or a measurement parameter `observe.*`, applied to the
prediction). `off` makes it a no-op: the model as configured. The diagnosis fits theta together
with the base material parameters (`BASE`, in log coordinates: a refit of stiffness and yield
must not masquerade as a new effect).

Numerical pseudo-effects (substeps, and grid resolution: a different compiled model) are checked
by `attribute` beside the physical candidates, so that discretisation error is not blamed on physics.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.diagnose.model import DiagnosisModel


@dataclass(frozen=True)
class Param:
    name: str          # shown in reports
    unit: str
    lo: float          # bounds of theta (natural units; log for log params)
    hi: float
    step: float        # finite-difference step and fitting scale
    log: bool = False  # theta is log(value)
    probe: float = 0.0  # screening step: the secant from off to off + probe ranks candidates
                        # (effects saturate: a tangent at off underrates them); 0: step


@dataclass
class Candidate:
    name: str
    kind: str                                   # physical | measurement | numerical
    region: str                                 # where it should act (documentation)
    params: tuple[Param, ...]
    off: np.ndarray                             # theta at which the candidate is a no-op
    apply: Callable[[np.ndarray, dict], dict]   # theta, model values -> parameter overrides
    doc: str = ""

    @property
    def k(self) -> int:
        return len(self.params)


def _vm(model: DiagnosisModel) -> Any:
    return model.solver.materials[model.material_name]


def base_parameters(model: DiagnosisModel) -> Candidate:
    """log E and log yield stress of the measured material (refit with every candidate)."""
    mat = model.material_name
    m = _vm(model)
    # the stiffest E the substep allows (elastic CFL dt < C dx / c, with 5% margin), so no fit
    # proposes a value the solver must refuse
    nu, rho = float(getattr(m, "nu", 0.3)), float(m.density)
    c_max = 0.95 * model.solver.stability.elastic_cfl * model.solver.grid.dx / model.solver.dt
    e_max = rho * c_max ** 2 * (1 + nu) * (1 - 2 * nu) / (1 - nu)
    p = [Param(f"{mat}.E", "Pa", np.log(1e3), np.log(e_max), 0.1, log=True)]
    if hasattr(m, "yield_stress"):
        p.append(Param(f"{mat}.yield_stress", "Pa", np.log(50.0), np.log(1e6), 0.1, log=True))
    off = np.log([float(getattr(m, q.name.split(".")[1])) for q in p])

    def apply(theta: np.ndarray, values: dict) -> dict:
        return {q.name: float(np.exp(t)) for q, t in zip(p, theta)}

    return Candidate("base", "base", "everywhere", tuple(p), off, apply, "stiffness and yield of the material")


def _scalar(name: str, key: str, unit: str, lo: float, hi: float, step: float, off: float, kind: str,
            region: str, doc: str, probe: float = 0.0) -> Candidate:
    return Candidate(name, kind, region, (Param(key, unit, lo, hi, step, probe=probe),), np.array([off]),
                     lambda th, v, _k=key: {_k: float(th[0])}, doc)


def library(model: DiagnosisModel) -> list[Candidate]:
    """Every candidate the model lacks (parameters at their off values in the model config)."""
    eff = model.solver.effects
    mat_name = model.material_name
    mat = _vm(model)
    out: list[Candidate] = []
    floor = eff["floor"]
    if floor.mode != "friction" or float(floor.friction) == 0.0:
        out.append(_scalar("floor_friction", "floor.friction", "-", 0.0, 1.2, 0.05, 0.0, "physical", "near floor",
                           "Coulomb friction of the table", probe=0.3))
    if "damping" not in eff or float(eff["damping"].rate) == 0.0 or not eff["damping"].active:
        out.append(_scalar("damping", "damping.rate", "1/s", 0.0, 200.0, 2.0, 0.0, "physical", "everywhere",
                           "viscous drag of the material's motion", probe=20.0))
    g = eff.get("gravity")
    if g is not None:
        d = np.asarray(g.direction, float)
        d = d / np.linalg.norm(d)
        if abs(d[2] + 1.0) < 1e-9:
            def tilt(theta: np.ndarray, values: dict) -> dict:
                return {"gravity.direction": (float(theta[0]), float(theta[1]), -1.0)}

            out.append(Candidate("gravity_tilt", "physical", "everywhere",
                                 (Param("gravity tilt x", "-", -0.15, 0.15, 0.01, probe=0.03),
                                  Param("gravity tilt y", "-", -0.15, 0.15, 0.01, probe=0.03)),
                                 np.zeros(2), tilt, "gravity off vertical: direction (tx, ty, -1)"))
        # bounds: a plausible calibration error of an accelerometer-levelled rig, not any value (a
        # gravity far off 9.81 would only absorb other misfits, e.g. the normal force of friction)
        out.append(_scalar("gravity_scale", "gravity.g", "m/s^2", 0.6 * float(g.g), 1.4 * float(g.g), 0.5,
                           float(g.g), "physical", "everywhere", "magnitude of gravity", probe=2.0))
    if hasattr(mat, "hardening") and float(mat.hardening) == 0.0:
        # scales from the benchmark's calibration: ~4e3 Pa moves particles by 10x an 0.8 mm sensor
        # noise in a press of a 2 kPa plasticine; a finite-difference step far above the value
        # sought (it was 2e4) gives a secant that the Gauss-Newton steps cannot use
        out.append(_scalar("hardening", f"{mat_name}.hardening", "Pa", 0.0, 5e5, 1e3, 0.0, "physical",
                           "near hand", "linear strain hardening of the yield stress", probe=5e3))
    if hasattr(mat, "viscosity") and float(mat.viscosity) == 0.0:
        # scales from the benchmark's calibration (session 11, reference worlds of repeated press,
        # push-slide and pinch): 8, 38 and 360 Pa s move particles by 1x, 3x and 10x an 0.8 mm noise
        # (the viscous overstress is viscosity x plastic strain rate, against a 2 kPa yield). The
        # probe of 1e4 and step of 1e3 it had lay far past all three: the screen's smallest secant
        # (625 Pa s) described a saturated material, the line search never reached 360, and the
        # benchmark's 10x dataset was attributed to floor friction
        out.append(_scalar("rate_dependent_yield", f"{mat_name}.viscosity", "Pa s", 0.0, 5e4, 20.0, 0.0,
                           "physical", "near hand", "yield stress rising with the plastic strain rate", probe=400.0))
    if "adhesion" not in eff or float(eff["adhesion"].traction) == 0.0:
        out.append(_scalar("floor_adhesion", "adhesion.traction", "Pa", 0.0, 5e3, 100.0, 0.0, "physical",
                           "near floor", "tensile bond to the table", probe=1000.0))
    if "hand_adhesion" not in eff or float(eff["hand_adhesion"].traction) == 0.0:
        # scale: a bond of rho g h (~300 Pa for 2 cm of plasticine) holds the dough's weight on a
        # finger's face; the probe is a few times that, where a lifted finger visibly pulls material
        out.append(_scalar("hand_adhesion", "hand_adhesion.traction", "Pa", 0.0, 5e3, 100.0, 0.0, "physical",
                           "near hand", "tensile bond of the material to the hand (stickiness)", probe=1000.0))
    out.append(_scalar("hand_friction", "hand.friction_scale", "-", 0.0, 10.0, 0.3, 1.0, "physical", "near hand",
                       "hand-object friction, as a factor on the model's coefficient", probe=1.0))
    out.append(_scalar("time_offset", "observe.time_offset", "s", -0.05, 0.05, 0.004, 0.0, "measurement",
                       "near hand", "camera clock behind the joint encoders (latency)", probe=0.01))

    def cloud_offset(theta: np.ndarray, values: dict) -> dict:
        return {"observe.extrinsic_offset": tuple(float(x) for x in theta)}

    # the rig's registration to the world of the hand and the table (a hand-eye / table calibration
    # error): the fused cloud sits displaced by (dx, dy, dz); the hand, from the joint encoders,
    # does not move with it. A per-camera error is not separable in a fused cloud (which camera saw
    # a point is not stored); the common part of it is this.
    out.append(Candidate("extrinsic_offset", "measurement", "everywhere",
                         tuple(Param(f"cloud offset {a}", "m", -0.01, 0.01, 5e-4, probe=2e-3) for a in "xyz"),
                         np.zeros(3), cloud_offset, "the measured cloud displaced rigidly from the world frame"))
    out.append(_scalar("depth_bias", "observe.depth_bias", "m", -0.01, 0.01, 5e-4, 0.0, "measurement",
                       "everywhere", "every depth reads this much too far (points move along their rays)",
                       probe=2e-3))
    return out


def numerical_variants(grid: bool = True) -> list[tuple[str, float]]:
    """(name, factor): the substep pseudo-effect (the same model at half the substep) and the grid
    resolution one (`refined_model`: half the cell size, particles and substep with it)."""
    return [("substeps", 0.5)] + ([("grid", 0.5)] if grid else [])


def refined_model(model: DiagnosisModel, factor: float = 0.5) -> DiagnosisModel:
    """The same model discretised finer: cell size, particle spacing and substep times `factor`
    (the elastic and velocity CFL limits scale with the cell), the same world (grid corner, extent
    and floor height kept: padding and resolution scaled by 1 / factor), particle capacity scaled
    by factor^-3. The measured surface lies half a spacing beyond the outermost particle centres
    plus what the rig adds (the balls' extra radius), so the surface offset loses half the spacing
    it gains: offset - (1 - factor) spacing / 2."""
    out = model.copy()
    g = out.solver.grid
    inv = 1.0 / factor
    if abs(inv - round(inv)) > 1e-9:
        raise ConfigError(f"grid refinement factor must be 1 / an integer, got {factor}")
    k = int(round(inv))
    g.dx = float(g.dx) * factor
    g.res = tuple(int(r) * k for r in g.res)
    g.padding = int(g.padding) * k
    out.solver.dt = float(out.solver.dt) * factor
    out.surface_offset = model.surface - (1.0 - factor) * model.particle_spacing / 2.0
    out.particle_spacing = model.particle_spacing * factor
    out.capacity = int(model.capacity) * k ** 3
    out.validate()
    return out


def augmented_solver_config(model: DiagnosisModel, extra_effects: dict, hand_shapes: list) -> Any:
    """The model's solver config with every library effect present at its off value and the hand
    proxies added, so one compiled engine serves every candidate. The off values are the model:
    a friction floor at mu = 0 is a slip floor, damping at rate 0 and adhesion at traction 0 act not."""
    from crosshand.sim.effects import Adhesion, ColliderAdhesion, Damping
    from crosshand.sim.effects.colliders.effect import Colliders

    cfg = copy.deepcopy(model.solver)
    floor = cfg.effects["floor"]
    if floor.mode == "slip":
        floor.mode, floor.friction = "friction", 0.0
    elif floor.mode == "sticky":
        raise ConfigError("model floor is sticky: floor friction cannot be diagnosed (use mode slip or friction)")
    if "damping" not in cfg.effects:
        cfg.effects["damping"] = Damping(rate=0.0)
    if "adhesion" not in cfg.effects:
        cfg.effects["adhesion"] = Adhesion(faces=["z-"], traction=0.0)
    if "hand_adhesion" not in cfg.effects:
        cfg.effects["hand_adhesion"] = ColliderAdhesion(colliders="hand", traction=0.0)
    for name, e in extra_effects.items():
        if name in cfg.effects:
            raise ConfigError(f"extra effect {name!r} is already in the model")
        cfg.effects[name] = copy.deepcopy(e)
    cfg.effects["hand"] = Colliders(shapes=hand_shapes)
    cfg.validate()
    return cfg


def base_values(cfg: Any) -> dict[str, Any]:
    """Every run-time parameter of a solver config with its configured value (None left out)."""
    out = {}
    for name, h in list(cfg.materials.items()) + list(cfg.effects.items()):
        for p in h.PARAMS:
            v = getattr(h, p)
            if v is not None:
                out[f"{name}.{p}"] = v
    return out


def combined(model: DiagnosisModel, parts: Sequence[tuple[Candidate, np.ndarray]]) -> dict[str, Any]:
    """Parameter overrides of several (candidate, theta) pairs applied together."""
    out: dict[str, Any] = {}
    for c, th in parts:
        out.update(c.apply(np.asarray(th, float), out))
    return out


def apply_to_model(model: DiagnosisModel, overrides: dict[str, Any]) -> DiagnosisModel:
    """A copy of the model with parameter overrides written into its config (the "add it" step):
    a missing damping or adhesion effect is added, a slip floor becomes a friction floor."""
    from crosshand.sim.effects import Adhesion, ColliderAdhesion, Damping

    out = model.copy()
    eff = out.solver.effects
    for key, value in overrides.items():
        if key.startswith("observe."):
            continue  # measurement effects correct the data, not the model
        inst, _, p = key.partition(".")
        if inst == "damping" and "damping" not in eff:
            eff["damping"] = Damping(rate=0.0)
        if inst == "adhesion" and "adhesion" not in eff:
            eff["adhesion"] = Adhesion(faces=["z-"], traction=0.0)
        if inst == "hand_adhesion" and "hand_adhesion" not in eff:
            eff["hand_adhesion"] = ColliderAdhesion(colliders="hand", traction=0.0)
        if inst == "floor" and p == "friction" and eff["floor"].mode != "friction":
            eff["floor"].mode = "friction"
        if inst == "hand" and p == "friction_scale":
            out.hand_friction = float(out.hand_friction * float(value))
            continue
        host = out.solver.materials.get(inst) or eff.get(inst)
        if host is None or p not in host.PARAMS:
            raise ConfigError(f"cannot add {key!r} to the model: no such parameter")
        setattr(host, p, tuple(value) if isinstance(value, (list, tuple, np.ndarray)) else float(value))
    out.validate()
    return out
