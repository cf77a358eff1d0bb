"""Closed loop in the simulator: observe -> plan -> execute -> repeat (`crosshand plan`).

One run: build the task env (scene 0 is the real one), reset it, then K times: read the PlanState
from the env, replan with the configured dynamics (a world-model checkpoint, or `simulator`: a
second env of `sim_batch` scenes that the oracle resets to the observed state for each candidate),
execute the first `execute` primitives of the plan in the env, and score the observed object
against the target (Chamfer; exact EMD by assignment). Writes into `out`:

    config.yaml     the resolved config
    metrics.json    per step: CD, EMD (m), the plan (primitives, predicted cost), replan seconds, how
                    far the hand lags its targets after it (hand_lag); the world model's kept hand
                    particles (hand_points)
    step_<k>.png    top and side view of the object (blue) against the target (red)
    run.gif         the steps as frames
Each file is written atomically; a rerun overwrites the directory's files.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.plan.cem import CEMConfig
from crosshand.plan.motion import ActionSpaceConfig
from crosshand.plan.targets import TargetConfig

COSTS = ("chamfer", "emd")
HOLD_REFERENCES = ("still", "observed")
HISTORY_FRAMES = 4  # object displacements kept for world models with history


@dataclass
class PlanRunConfig:
    env: str = "configs/envs/plasticine_tiny.yaml"  # env preset (its `type` is the task)
    env_overrides: list[str] = field(default_factory=list)  # dotted overrides of the env preset
    hand: str = "ability"
    seed: int = 0                      # env reset seed
    target: TargetConfig = field(default_factory=TargetConfig)
    dynamics: str = "simulator"        # simulator | a world-model checkpoint (.pt)
    device: str = "cpu"                # world model and FK device
    sim_batch: int = 4                 # scenes of the oracle's env (candidates simulated together)
    hand_points: Optional[int] = None  # world-model dynamics: hand particles kept (FPS), as the model was
                                       # trained (a sweep's hand_points); None: the checkpoint's record
                                       # (0, all of the hand's, for checkpoints older than the record); a
                                       # value that contradicts the record is refused
    cost: str = "chamfer"              # chamfer | emd (geomloss Sinkhorn) while planning
    table_penalty: float = 10.0        # per metre of hand below the table
    action: ActionSpaceConfig = field(default_factory=ActionSpaceConfig)
    planner: CEMConfig = field(default_factory=CEMConfig)
    replans: int = 3                   # K
    execute: int = 1                   # primitives executed per replan
    hold_if_worse: bool = True         # execute nothing when the best plan's predicted cost (penalties
                                       # aside) is not below the reference by hold_margin (no candidate helps)
    hold_reference: str = "still"      # still: the dynamics' own prediction of holding the hand still
                                       # (a model's bias is in both sides); observed: the observed object's cost
    hold_margin: float = 0.0           # m of cost a plan must be predicted to gain over the reference
    hold_margin_adaptive: bool = False  # raise the margin to the mean error of the gains predicted for the
                                        # steps executed so far in this run (how far the dynamics have
                                        # proven wrong about what an action gains); one extra prediction
                                        # per replan (two when execute < action.horizon)
    out: str = "runs/plan"
    gif: bool = True

    def validate(self) -> None:
        self.action.validate()
        self.planner.validate()
        check_hold_settings(self.hold_reference, self.hold_margin)
        if self.hold_margin_adaptive and not self.hold_if_worse:
            raise ConfigError("hold_margin_adaptive needs hold_if_worse: true (it sets the margin of the hold rule)")
        if self.cost not in COSTS:
            raise ConfigError(f"cost {self.cost!r}: choose one of {', '.join(COSTS)}")
        if self.hand_points is not None and self.hand_points < 0:
            raise ConfigError(f"hand_points must be >= 0 (0: every hand particle), got {self.hand_points}")
        if self.replans < 1 or not 1 <= self.execute <= self.action.horizon or self.sim_batch < 1:
            raise ConfigError(f"replans >= 1, 1 <= execute <= action.horizon ({self.action.horizon}) and "
                              f"sim_batch >= 1 needed, got {self.replans}, {self.execute}, {self.sim_batch}")
        if self.dynamics != "simulator" and not Path(self.dynamics).is_file():
            raise ConfigError(f"dynamics {self.dynamics!r}: give `simulator` or an existing checkpoint file")


def check_hold_settings(reference: str, margin: float, where: str = "") -> None:
    """The hold rule's settings (here and in the deploy planner, `where` its key prefix): a known
    reference and a finite margin >= 0."""
    if reference not in HOLD_REFERENCES:
        raise ConfigError(f"{where}hold_reference {reference!r}: choose one of {', '.join(HOLD_REFERENCES)}")
    if not np.isfinite(margin) or margin < 0:
        raise ConfigError(f"{where}hold_margin must be a finite cost >= 0, got {margin}")


def should_hold(plan_cost: float, reference_cost: float, margin: float = 0.0) -> bool:
    """Execute nothing unless the best plan is predicted to beat the reference by more than margin
    (a NaN on either side holds: nothing is known to help)."""
    return not plan_cost < reference_cost - margin


def gain_error(reference_predicted: float, after_predicted: float, before_observed: float,
               after_observed: float) -> float:
    """How wrong the dynamics were about what an executed action gains: the predicted gain (the
    reference's predicted cost less the executed motion's) against the realised one (the observed
    cost before less after; holding still is taken to leave the object as observed, true of an
    object at rest). A bias shared by both predictions cancels, as in the hold rule itself."""
    return abs((reference_predicted - after_predicted) - (before_observed - after_observed))


def adaptive_margin(base: float, gain_errors: list[float]) -> float:
    """The hold margin of the next replan: at least `base`, at least the mean gain error so far."""
    finite = [e for e in gain_errors if np.isfinite(e)]
    return max(base, float(np.mean(finite))) if finite else base


def score(obj: np.ndarray, target: Any) -> dict[str, float]:
    from crosshand.plan.costs import chamfer_np, exact_emd

    pts = target.points() if callable(getattr(target, "points", None)) else target.points
    return {"cd": chamfer_np(obj, pts), "emd": exact_emd(obj, pts)}


def build_env(cfg: PlanRunConfig, batch: int = 1):
    from crosshand.sim.envs import load_env_config, make_env

    return make_env(load_env_config(cfg.env, [f"hand={cfg.hand}", f"batch={batch}", *cfg.env_overrides]))


def world_model_dynamics(cfg: PlanRunConfig):
    """The checkpoint's model as dynamics, keeping the hand particles it was trained on (a hand_points
    that contradicts the checkpoint's record is a ConfigError: plan/dynamics.checkpoint_hand_points)."""
    from crosshand.plan.dynamics import WorldModelDynamics

    return WorldModelDynamics.from_checkpoint(cfg.dynamics, cfg.device, chunk=cfg.planner.samples,
                                              hand_points=cfg.hand_points)


def build_mpc(cfg: PlanRunConfig, env: Any, target: Any, dynamics: Any = None):
    """The MPC of a run: the env's hand and task, the configured dynamics, cost and planner."""
    from crosshand.plan.cem import PlanSearch
    from crosshand.plan.costs import BoxPoseCost, ChamferCost, SinkhornEMDCost, TablePenalty
    from crosshand.plan.dynamics import SimulatorDynamics
    from crosshand.plan.motion import ActionSpace
    from crosshand.plan.mpc import MPC

    space = ActionSpace(env.hand, env.spec.task, cfg.action, device=cfg.device)
    if dynamics is None:
        if cfg.dynamics == "simulator":
            dynamics = SimulatorDynamics(build_env(cfg, cfg.sim_batch))
        else:
            dynamics = world_model_dynamics(cfg)
    if env.spec.task == "push":
        cost = BoxPoseCost()
    else:
        cost = ChamferCost() if cfg.cost == "chamfer" else SinkhornEMDCost()
    search = PlanSearch(len(space.names), space.horizon, space.param_dim, cfg.planner, active=space.active)
    return MPC(dynamics, cost, search, space, target, penalties=[TablePenalty(cfg.table_penalty)])


def run(cfg: PlanRunConfig, progress: bool = True, dynamics: Any = None,
        on_step: Optional[Callable[[int, dict], None]] = None, env: Any = None) -> dict:
    """The closed loop (module doc); returns the metrics written to metrics.json.

    env: an env built by `build_env(cfg)` to run in (reset to cfg.seed here; the caller closes it),
    so a series of runs on one hand pays for building it once (bench/table1.py); None: built and
    closed here. Likewise `dynamics` (e.g. one SimulatorDynamics per hand)."""
    from crosshand.core.config import save_config
    from crosshand.core.progress import progress_bar
    from crosshand.plan.dynamics import PlanState
    from crosshand.plan.render import render_frames
    from crosshand.plan.targets import make_target
    from crosshand.sim import backend
    from crosshand.sim.envs.base import Action

    cfg.validate()
    backend.init("cpu" if cfg.device == "cpu" else "auto")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    if dynamics is None and cfg.dynamics != "simulator":  # the checkpoint first: its refusals before the env's build
        dynamics = world_model_dynamics(cfg)
    own_env = env is None
    env = build_env(cfg) if own_env else env
    obs = env.reset(cfg.seed)
    target = make_target(cfg.target, getattr(env, "box_points", None))
    mpc = build_mpc(cfg, env, target, dynamics)
    objs = [np.asarray(obs.object_particles[0], np.float64)]
    recent = [objs[0]]  # observed object frames, oldest first: the history of models that use it
    steps = [{"step": 0, **score(objs[0], target), "hand_lag": hand_lag(env)}]
    gain_errors: list[float] = []  # per executed replan (hold_margin_adaptive)
    bar = progress_bar() if progress else None
    if bar is not None:
        bar.start()
        task = bar.add_task("plan", total=cfg.replans * cfg.planner.iterations)
    try:
        for k in range(cfg.replans):
            state = PlanState.from_env(env)
            if len(recent) > 1:  # displacements of the last frames, newest first [No, k, 3]
                state.object_history = np.stack(np.diff(np.stack(recent), axis=0)[::-1], 1)

            def tick(it: int, best: float) -> None:
                if bar is not None:
                    bar.update(task, advance=1, description=f"replan {k + 1}/{cfg.replans} best {best * 1e3:.2f}e-3")

            plan = mpc.replan(state, executed=cfg.execute, on_iteration=tick)
            now = observed_cost(mpc, state.object_particles)
            still = mpc.predict_still(state) if cfg.hold_if_worse and cfg.hold_reference == "still" else None
            margin = adaptive_margin(cfg.hold_margin, gain_errors) if cfg.hold_margin_adaptive else cfg.hold_margin
            held = cfg.hold_if_worse and should_hold(plan.task_cost, now if still is None else still, margin)
            q, w = plan.actions(cfg.execute)
            for t in range(0 if held else len(q)):
                obs = env.step(Action(q[t][None], w[t][None]))
                recent = (recent + [np.asarray(obs.object_particles[0], np.float64)])[-HISTORY_FRAMES - 1:]
            objs.append(np.asarray(obs.object_particles[0], np.float64))
            gain = None
            if cfg.hold_margin_adaptive and not held:
                gain = _executed_gain(cfg, mpc, state, plan, now, still, observed_cost(mpc, objs[-1]))
                gain_errors.append(gain["error"])
            row = {"step": k + 1, **score(objs[-1], target), "predicted_cost": plan.task_cost, "predicted_cost_with_penalties": plan.cost,
                   "cost_before": now, "predicted_cost_still": still,
                   "held": held, "hold_margin": margin, "executed_gain": gain, "hand_lag": hand_lag(env),
                   "plan": [{"name": n, "params": p} for n, p in plan.primitives],
                   "executed": cfg.execute, "replan_s": plan.seconds, "evaluations": plan.evaluations}
            steps.append(row)
            if on_step is not None:
                on_step(k, row)
    finally:
        if bar is not None:
            bar.stop()
    metrics = {"hand": cfg.hand, "task": env.spec.task, "target": getattr(target, "name", ""),
               "dynamics": cfg.dynamics, "hand_points": getattr(mpc.dynamics, "hand_points", None), "steps": steps,
               "initial": {"cd": steps[0]["cd"], "emd": steps[0]["emd"]},
               "final": {"cd": steps[-1]["cd"], "emd": steps[-1]["emd"]}}
    _write_json(out / "metrics.json", metrics)
    pts = target.points() if callable(getattr(target, "points", None)) else target.points
    render_frames(objs, pts, out, [f"step {s['step']}: CD {s['cd'] * 1e3:.2f}e-3 m, EMD {s['emd'] * 1e3:.2f}e-3 m"
                                   for s in steps], gif=cfg.gif)
    if own_env:
        env.close()
    return metrics


def hand_lag(env: Any) -> dict[str, float]:
    """How far scene 0's hand is behind its commanded targets now: wrist position (m) and largest joint
    (rad). The drives lag a fast motion; a hand that has not caught up keeps moving, and may move the
    object, after its primitive ended (action.settle_steps holds the targets for it)."""
    q_target, w_target = env.targets()
    q, _, w = env.measured()
    return {"wrist_m": float(np.linalg.norm(np.asarray(w_target[0, :3], np.float64) - w[0, :3])),
            "joint_rad": float(np.abs(np.asarray(q_target[0], np.float64) - q[0]).max()) if q.shape[1] else 0.0}


def observed_cost(mpc: Any, obj: np.ndarray) -> float:
    """The planning cost of an observed object [No, 3] (the units the hold rule compares)."""
    import torch

    return float(mpc.cost(torch.as_tensor(np.asarray(obj)[None], dtype=torch.float32), mpc.target)[0])


def _executed_gain(cfg: PlanRunConfig, mpc: Any, state: Any, plan: Any, before: float, still: Optional[float],
                   after: float) -> dict[str, float]:
    """Predicted and realised gain of the executed part of a plan, and the error between them. The
    plan's predicted cost is its whole horizon's: when only a prefix ran, that prefix (and, for the
    still reference, holding still as long) is predicted once more from the same state."""
    n = cfg.execute
    whole = n == cfg.action.horizon
    after_pred = plan.task_cost if whole else mpc.predict_cost(state, plan.motion.prefix(n))  # particles kept
    if still is None:  # the observed reference
        reference = before
    else:
        reference = still if whole else mpc.predict_still(state, n)
    return {"predicted": reference - after_pred, "realised": before - after,
            "error": gain_error(reference, after_pred, before, after)}


def _write_json(path: Path, data: dict) -> None:
    from crosshand.core.atomic import write_bytes_atomic

    write_bytes_atomic(path, (json.dumps(data, indent=1) + "\n").encode())
