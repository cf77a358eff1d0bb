"""The crosshand episode schema, stated once: root attributes and datasets with dtypes and shapes.

Writer, reader and validator are all driven by the tables below, so a change to the schema is a
change here (plus `SCHEMA_VERSION` and docs/h5_schema.md). Shapes use symbols bound by the first
dataset that has them: T frames, Ne hand particles, No object particles, n_dof joints, n_links
links, n_wrist (7 for a pose action, 6 for a delta action); "T-1" is one per transition.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCHEMA_NAME = "crosshand.episode"
SCHEMA_VERSION = 1
UNITS = "SI: m, s, kg, N, Pa, rad"
FRAME = "world z-up, gravity -z; quaternions wxyz (scalar first); poses are xyz + wxyz"
DOMAINS = ("sim", "real")
QPOS_ACTION_KINDS = ("target", "delta")  # absolute PD joint targets, or target - measured qpos
# pose: absolute wrist target xyz + wxyz [7]; delta: world-frame translation + rotation vector [6]
WRIST_ACTION_KINDS = {"pose": 7, "delta": 6}
LABELS_SCHEMA = "crosshand.labels"


@dataclass(frozen=True)
class DatasetSpec:
    path: str  # inside the file
    field: str  # Episode attribute
    dtype: np.dtype
    dims: tuple  # symbols (str) or fixed ints
    axis0: str  # "frame" (per frame, T), "transition" (T-1) or "static"
    doc: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", np.dtype(self.dtype))


DATASETS: tuple[DatasetSpec, ...] = (
    DatasetSpec("hand/particles", "hand_particles", np.float32, ("T", "Ne", 3), "frame",
                "hand surface particles from FK of hand/qpos and hand/wrist_pose, m"),
    DatasetSpec("hand/link_ids", "hand_link_ids", np.int32, ("Ne",), "static",
                "link of each hand particle, an index into attr link_names"),
    DatasetSpec("hand/qpos", "hand_qpos", np.float32, ("T", "n_dof"), "frame",
                "measured joint positions, rad or m, in the order of attr joint_names"),
    DatasetSpec("hand/wrist_pose", "wrist_pose", np.float32, ("T", 7), "frame",
                "wrist (hand root) pose in the world: xyz m + quaternion wxyz"),
    DatasetSpec("object/particles", "object_particles", np.float32, ("T", "No", 3), "frame",
                "object particles, m; the same material points in every frame iff has_correspondence"),
    DatasetSpec("action/qpos", "action_qpos", np.float32, ("T-1", "n_dof"), "transition",
                "joint-space action applied from frame t to t+1 (attr kind: target | delta)"),
    DatasetSpec("action/wrist", "action_wrist", np.float32, ("T-1", "n_wrist"), "transition",
                "wrist action from frame t to t+1 (attr kind: pose [7] | delta [6])"),
    DatasetSpec("action/hand_displacement", "hand_displacement", np.float32, ("T-1", "Ne", 3), "transition",
                "hand/particles[t+1] - hand/particles[t], m: the world model's action"),
    DatasetSpec("contact", "contact", np.bool_, ("T", "n_links"), "frame",
                "per link, touching the object at frame t (columns follow link_names)"),
)
DATASET_BY_PATH = {d.path: d for d in DATASETS}

# Root attributes, every one required: name -> what it holds
ROOT_ATTRS: dict[str, str] = {
    "schema": f"always {SCHEMA_NAME!r}",
    "schema_version": f"int, this is version {SCHEMA_VERSION}",
    "units": f"{UNITS!r}",
    "frame": f"{FRAME!r}",
    "dt": "float > 0, seconds between frames",
    "domain": "'sim' or 'real'",
    "embodiment": "hand uid from the robots registry (e.g. 'allegro', 'human')",
    "task": "'plasticine', 'push', ...",
    "seed": "int, the episode's random seed (-1 if none)",
    "code_version": "git describe of the writing code, else the package version",
    "config": "the resolved generating config, YAML text ('' if none)",
    "params": "material and effect parameters, JSON text of an object; never hidden ones",
    "has_correspondence": "bool: object particle i is the same material point in every frame",
    "created": "ISO 8601 time of writing, UTC",
}
EXTRA_GROUP = "extra"
