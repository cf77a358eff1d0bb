"""Episode in memory: the arrays of one episode file plus its describing metadata."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from crosshand.core.io.schema import DATASETS, SCHEMA_VERSION


@dataclass
class EpisodeMeta:
    """Root attributes of an episode file (see docs/h5_schema.md)."""
    dt: float  # s between frames
    domain: str  # "sim" | "real"
    embodiment: str  # hand uid
    task: str  # "plasticine" | "push" | ...
    link_names: list[str]  # hand links; hand/link_ids and contact columns index this list
    joint_names: list[str]  # order of hand/qpos and action/qpos columns
    seed: int = -1
    config: str = ""  # resolved generating config, YAML text
    params: dict[str, Any] = field(default_factory=dict)  # material/effect parameters (JSON-able, no hidden ones)
    has_correspondence: bool = True
    qpos_action: str = "target"  # "target" (absolute PD targets) | "delta" (target - measured qpos)
    wrist_action: str = "pose"  # "pose" [7]: xyz + wxyz target | "delta" [6]: world translation + rotation vector
    code_version: str | None = None  # None: filled by write_episode
    created: str | None = None  # ISO 8601 UTC; None: filled by write_episode
    schema_version: int = SCHEMA_VERSION  # as stored in the file (always the current one when writing)


@dataclass
class Episode:
    """Arrays of one episode. Shapes: T frames, Ne hand / No object particles, n_dof joints, n_links links.

    hand_displacement may be left None: write_episode fills it as hand_particles[1:] - hand_particles[:-1].
    extra: per-frame extras [T, ...] (e.g. "object_visible" [T, No] bool); extra_static: anything else
    (e.g. "camera_intrinsics" [n_cam, 3, 3]). Both are stored under extra/.
    """
    meta: EpisodeMeta
    hand_particles: np.ndarray  # [T, Ne, 3] f32, m
    hand_link_ids: np.ndarray  # [Ne] i32
    hand_qpos: np.ndarray  # [T, n_dof] f32
    wrist_pose: np.ndarray  # [T, 7] f32, xyz + wxyz
    object_particles: np.ndarray  # [T, No, 3] f32, m
    action_qpos: np.ndarray  # [T-1, n_dof] f32
    action_wrist: np.ndarray  # [T-1, 7 | 6] f32 (meta.wrist_action says which)
    contact: np.ndarray  # [T, n_links] bool
    hand_displacement: np.ndarray | None = None  # [T-1, Ne, 3] f32, m
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    extra_static: dict[str, np.ndarray] = field(default_factory=dict)

    # Convenience views of the metadata that readers use most.
    @property
    def n_frames(self) -> int:
        return int(np.shape(self.hand_particles)[0])

    @property
    def domain(self) -> str:
        return self.meta.domain

    @property
    def embodiment(self) -> str:
        return self.meta.embodiment

    @property
    def task(self) -> str:
        return self.meta.task

    @property
    def dt(self) -> float:
        return self.meta.dt

    @property
    def has_correspondence(self) -> bool:
        return self.meta.has_correspondence

    @property
    def schema_version(self) -> int:
        return self.meta.schema_version

    def with_displacement(self) -> "Episode":
        """This episode with hand_displacement filled from the hand particles if it was None."""
        if self.hand_displacement is not None:
            return self
        hp = np.asarray(self.hand_particles, dtype=np.float32)
        return _replace(self, hand_displacement=hp[1:] - hp[:-1])

    def frames(self, frames: slice | int) -> "Episode":
        """A window of frames [a, b) (step 1): per-frame arrays [a:b], actions of its b-a-1 transitions.
        Equal to EpisodeFile.read(frames) on the file this episode was written to."""
        a, b = frame_window(frames, self.n_frames)
        ep = self.with_displacement()
        sliced = {}
        for spec in DATASETS:
            arr = getattr(ep, spec.field)
            sliced[spec.field] = (arr[a:b] if spec.axis0 == "frame" else arr[a:max(a, b - 1)]
                                  if spec.axis0 == "transition" else arr)
        return Episode(meta=ep.meta, **sliced, extra={k: v[a:b] for k, v in ep.extra.items()},
                       extra_static=dict(ep.extra_static))


def frame_window(frames: slice | int | None, T: int) -> tuple[int, int]:
    """A contiguous frame selection -> [a, b) within [0, T); ValueError for steps or empty windows."""
    if frames is None:
        return 0, T
    if isinstance(frames, (int, np.integer)):
        i = int(frames) + (T if frames < 0 else 0)
        if not 0 <= i < T:
            raise IndexError(f"frame {frames} out of range for {T} frames")
        return i, i + 1
    if not isinstance(frames, slice):
        raise TypeError(f"frames must be a slice, an int or None, got {type(frames).__name__}")
    a, b, step = frames.indices(T)
    if step != 1:
        raise ValueError(f"frames must be a contiguous slice (step 1): actions join consecutive frames, got step {step}")
    if b <= a:
        raise ValueError(f"empty frame window {frames} of {T} frames")
    return a, b


def _replace(ep: Episode, **changes: Any) -> Episode:
    kw = {f.name: getattr(ep, f.name) for f in fields(ep)}
    kw.update(changes)
    return Episode(**kw)
