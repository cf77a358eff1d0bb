"""A batch of particle scenes as one flat set of points (the particle wrapper's input)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import torch


@dataclass
class ParticleBatch:
    """B scenes, points concatenated scene by scene (batch vectors sorted ascending).

    obj_pos [No, 3] m          object particles at t
    obj_batch [No] long        scene of each object particle
    hand_pos [Nh, 3] m         hand particles at t
    hand_disp [Nh, 3] m        hand particle displacement t -> t+1 (the action)
    hand_batch [Nh] long
    num_graphs                 B
    obj_hist [No, k, 3] m      optional: object displacements of the k previous steps, newest first
    obj_cluster [No] long      optional: cluster label of each object particle, local to its scene
    obj_next [No, 3] m         optional (training/eval): object particles at t+1
    next_batch [No'] long      optional: scene of each obj_next point when obj_next is a separate
                               resampled cloud (no correspondences); None means obj_next pairs with obj_pos
    has_corr [B] bool          optional: whether obj_next corresponds point to point with obj_pos
    future_hand_disp [K-1, Nh, 3] m   optional (multi-step training): hand displacements of the
                               steps after this one
    future_obj [K-1, No, 3] m  optional (multi-step training): object particles at t+2 .. t+K
    obj_base [No, 3] m         optional: the model's base displacement (physics_prior.py; a gated base: [No, 6], its two candidates), set by the
                               model itself so that its features and its output use one computation
    obj_prior [No, 3k] m       optional: displacements of the model's prior_inputs predictors, set by the model
    obj_pos_clean [No, 3] m    optional (training with input noise): obj_pos without the noise
    obj_hist_clean [No, k, 3] m  optional: obj_hist without the noise
    obj_ref [No, 3] m          optional (training on measured clouds): a second draw of frame t's cloud,
                               the sampling-bias control variate of learn/train/objective.py
    meta                       per scene dicts (embodiment, domain, episode, t) for evaluation
    """

    obj_pos: torch.Tensor
    obj_batch: torch.Tensor
    hand_pos: torch.Tensor
    hand_disp: torch.Tensor
    hand_batch: torch.Tensor
    num_graphs: int
    obj_hist: torch.Tensor | None = None
    obj_cluster: torch.Tensor | None = None
    obj_next: torch.Tensor | None = None
    next_batch: torch.Tensor | None = None
    has_corr: torch.Tensor | None = None
    future_hand_disp: torch.Tensor | None = None
    future_obj: torch.Tensor | None = None
    obj_base: torch.Tensor | None = None
    obj_prior: torch.Tensor | None = None
    obj_pos_clean: torch.Tensor | None = None
    obj_hist_clean: torch.Tensor | None = None
    obj_ref: torch.Tensor | None = None
    meta: list[dict[str, Any]] = field(default_factory=list)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> "ParticleBatch":
        moved = {}
        for f in fields(self):
            v = getattr(self, f.name)
            moved[f.name] = v.to(device, non_blocking=non_blocking) if isinstance(v, torch.Tensor) else v
        return ParticleBatch(**moved)

    def replace(self, **changes: Any) -> "ParticleBatch":
        return replace(self, **changes)
