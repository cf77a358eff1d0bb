"""Model-predictive control: sample primitive plans, roll them out, score them, return the best.

    mpc = MPC(dynamics, cost, sampler, target, penalties=[TablePenalty()])
    plan = mpc.replan(state)            # PlanState -> Plan
    env_actions = plan.actions(n)       # the first n primitives as joint + wrist targets

One replan = `sampler.cfg.iterations` rounds of: draw candidates (PlanSearch), map them to commanded
hand motions and FK hand particles (ActionSpace), predict the final object particles (Dynamics),
score cost(pred, target) + sum of penalties(motion), refit. `replan` warm-starts from the previous
distribution shifted by the executed steps (`warm_start`), as receding-horizon MPC does.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

import numpy as np
import torch

from crosshand.core.errors import SimulationError
from crosshand.plan.cem import PlanSearch
from crosshand.plan.costs import Cost, Penalty
from crosshand.plan.dynamics import Dynamics, PlanState
from crosshand.plan.motion import ActionSpace, HandMotion


@dataclass
class Plan:
    """The best plan of a replan."""

    primitives: list[tuple[str, dict[str, float]]]   # per plan step: name, parameters
    motion: HandMotion                               # its commanded motion (S = 1)
    cost: float                                      # predicted cost (+ penalties) of the whole plan
    task_cost: float                                 # the predicted cost alone (without the penalties)
    predicted: np.ndarray                            # [No, 3] predicted final object particles
    history: list[float] = field(default_factory=list)  # best cost after each iteration
    seconds: float = 0.0                             # wall time of the replan
    evaluations: int = 0                             # candidates scored

    def actions(self, n_primitives: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]:
        """Joint targets [T, dof] and wrist targets [T, 7] of the first n primitives (all: None)."""
        n = len(self.primitives) if n_primitives is None else int(n_primitives)
        T = n * self.motion.steps_per_primitive
        return self.motion.q[0, 1:T + 1], self.motion.wrist_poses()[0, 1:T + 1]


class MPC:
    def __init__(self, dynamics: Dynamics, cost: Cost, sampler: PlanSearch, space: ActionSpace, target: Any,
                 penalties: Sequence[Penalty] = (), warm_start: bool = True):
        self.dynamics, self.cost, self.sampler, self.space = dynamics, cost, sampler, space
        self.target = target
        self.penalties = list(penalties)
        self.warm_start = warm_start
        self._planned = False

    def score(self, state: PlanState, choice: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, torch.Tensor, HandMotion]:
        """Costs [S] of candidate plans, their predicted final objects [S, No, 3] and motions."""
        motion = self.space.particles(self.space.motion(choice, u, state.qpos, state.wrist))
        pred = self.dynamics(state, motion)
        c = self.cost(pred, self.target).to(torch.float64).cpu()
        for p in self.penalties:
            c = c + p(motion).to(torch.float64).cpu()
        return c.numpy(), pred, motion

    def predict_cost(self, state: PlanState, motion: HandMotion) -> float:
        """The predicted cost (penalties aside) of the first sample of `motion` (hand particles filled)."""
        pred = self.dynamics(state, motion.select([0]))
        return float(self.cost(pred[:1], self.target).to(torch.float64).cpu()[0])

    def still_motion(self, state: PlanState, n_primitives: Optional[int] = None) -> HandMotion:
        """The hand held still for n plan steps (None: a whole plan), FK particles filled."""
        motion = self.space.still(state.qpos, state.wrist)
        motion = motion if n_primitives is None else motion.prefix(n_primitives)
        return self.space.particles(motion)

    def predict_still(self, state: PlanState, n_primitives: Optional[int] = None) -> float:
        """The predicted cost (penalties aside) of holding the hand still for a plan's length (or n
        plan steps): what the dynamics expect without any action, the fair reference for "does the
        best plan help?" (a model's bias toward or away from the target is in both predictions)."""
        return self.predict_cost(state, self.still_motion(state, n_primitives))

    def replan(self, state: PlanState, executed: int = 1,
               on_iteration: Optional[Callable[[int, float], None]] = None) -> Plan:
        """Search from `state`; `executed`: plan steps run since the last replan (warm start shift)."""
        t0 = time.perf_counter()
        if self._planned and self.warm_start:
            for _ in range(min(executed, self.space.horizon)):
                self.sampler.shift()
        else:
            self.sampler.reset()
        self._planned = True
        best: dict[str, Any] = {"cost": np.inf}

        def evaluate(choice: np.ndarray, u: np.ndarray) -> np.ndarray:
            c, pred, motion = self.score(state, choice, u)
            i = int(np.argmin(np.where(np.isfinite(c), c, np.inf)))
            if c[i] < best["cost"]:  # the search keeps the same best: remember its prediction and motion
                best.update(cost=float(c[i]), pred=pred[i].detach().cpu().numpy(), motion=motion.select([i]))
            return c

        result = self.sampler.search(evaluate, on_iteration)
        if "motion" not in best:
            raise SimulationError(f"replan: all {result.evaluations} candidate plans had a non-finite cost")
        motion = best["motion"]
        task = float(self.cost(torch.as_tensor(best["pred"][None]), self.target)[0])
        return Plan(primitives=motion.primitives(0), motion=motion, cost=best["cost"], task_cost=task,
                    predicted=best["pred"],
                    history=result.history, seconds=time.perf_counter() - t0, evaluations=result.evaluations)
