"""Planning on any hand: model-predictive control over motion primitives (paper Sec. II-D).

Joint-space samples of a hand's primitives are mapped through its forward kinematics to particle
displacement fields, rolled out by a dynamics (a world-model checkpoint or the simulator), scored
against a target, and the best plan is executed; then re-plan. Stable API (what `real/` builds on):

    from crosshand.plan import (ActionSpace, ActionSpaceConfig, CEMConfig, PlanSearch, MPC, PlanState,
                                WorldModelDynamics, SimulatorDynamics, ChamferCost, SinkhornEMDCost,
                                BoxPoseCost, TablePenalty)
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=3, steps=10, return_steps=2))
    sampler = PlanSearch(len(space.names), space.horizon, space.param_dim, CEMConfig(samples=300),
                         active=space.active)
    mpc = MPC(WorldModelDynamics.from_checkpoint("best.pt"), SinkhornEMDCost(), sampler, space,
              target, penalties=[TablePenalty()])
    plan = mpc.replan(PlanState(object_particles=X_obj, qpos=q, wrist=W))   # -> Plan
    qpos_targets, wrist_targets = plan.actions(1)    # [T, dof], [T, 7]: the first primitive

Protocols (any callable with the signature works):
    Dynamics(state: PlanState, motion: HandMotion) -> predicted object particles [S, No, 3] (torch)
    Cost(pred [S, No, 3], target) -> [S]          Penalty(motion: HandMotion) -> [S]

Parts: motion.py (primitive plans <-> commanded joint/wrist motion, FK particles and displacements),
cem.py (CEM / MPPI), dynamics.py (PlanState, world-model and simulator dynamics), costs.py (Chamfer,
Sinkhorn EMD, exact EMD for evaluation, box pose, table penalty), targets.py (letters, point-cloud
files, box poses), mpc.py (MPC, Plan), closed_loop.py (observe -> plan -> execute in the simulator).
"""
from __future__ import annotations

from typing import Any

_EXPORTS = {
    "ActionSpace": "motion", "ActionSpaceConfig": "motion", "HandMotion": "motion",
    "CEMConfig": "cem", "PlanSearch": "cem", "minimize_box": "cem",
    "PlanState": "dynamics", "Dynamics": "dynamics", "WorldModelDynamics": "dynamics",
    "SimulatorDynamics": "dynamics",
    "Cost": "costs", "Penalty": "costs", "ChamferCost": "costs", "SinkhornEMDCost": "costs",
    "BoxPoseCost": "costs", "TablePenalty": "costs", "exact_emd": "costs", "chamfer_np": "costs",
    "MPC": "mpc", "Plan": "mpc",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    # lazy: importing crosshand.plan pulls in neither torch nor the simulator
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"crosshand.plan.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'crosshand.plan' has no attribute {name!r}")
