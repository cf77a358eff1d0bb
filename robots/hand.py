"""A loaded hand: its description checked against its URDF, plus lazily built derived data
(kinematics per device, surface particles, primitives).

    hand = crosshand.robots.registry.get_hand("ability")
    hand.dof, hand.joint_names, hand.lower, hand.upper     # actuated joints, effective limits
    kin = hand.kinematics("cpu")                           # batched FK -> link poses, particles
    hand.particles()                                       # HandParticles (link frames)

Effective limits: a leader's range is narrowed so that every mimic follower
(q_f = m * q_l + b) stays inside its own URDF range too; e.g. the Ability fingers' q1 upper limit
becomes (2.6586 - 0.7235) / 1.0585 = 1.828 rad instead of 2.094.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crosshand.robots.asset_paths import asset_path
from crosshand.core.errors import AssetError, ConfigError
from crosshand.core.frames import pose_to_matrix

from crosshand.robots.description import HandDescription
from crosshand.robots.urdf import UrdfRobot, load_urdf


@dataclass(frozen=True)
class MimicJoint:
    follower: str
    leader: str
    multiplier: float
    offset: float


class Hand:
    def __init__(self, description: HandDescription):
        description.validate()
        self.description = description
        self.uid = description.uid
        path = Path(description.urdf)
        self.urdf_path = path if path.is_absolute() else asset_path(path)
        if not self.urdf_path.is_file():
            raise AssetError(f"hand {self.uid}: URDF missing: {self.urdf_path}")
        self.urdf: UrdfRobot = load_urdf(self.urdf_path)
        self._check_joints()
        self.link_names: list[str] = list(self.urdf.link_order)
        if description.base_link not in self.urdf.links:
            raise ConfigError(f"hand {self.uid}: base_link {description.base_link!r} is not a link of "
                              f"{self.urdf_path}; links: {self.link_names}")
        for fname, f in description.fingers.items():
            if f.tip_link not in self.urdf.links:
                raise ConfigError(f"hand {self.uid}: fingers.{fname}.tip_link {f.tip_link!r} is not a link of "
                                  f"{self.urdf_path}")
        # x_root = T_root_base @ x_base, through fixed joints only.
        self.T_root_base = self.urdf.fixed_transform(self.urdf.root, description.base_link)
        m = description.wrist_mount
        self.T_wrist_base = pose_to_matrix(np.asarray(m.pos, float), np.asarray(m.quat, float))
        # World pose of the URDF root for a wrist pose W: W @ T_wrist_root.
        self.T_wrist_root = self.T_wrist_base @ np.linalg.inv(self.T_root_base)
        self.rest_q = np.array([np.clip(description.rest_pose.get(j, 0.0), lo, hi)
                                for j, lo, hi in zip(self.joint_names, self.lower, self.upper)])
        for j, v in description.rest_pose.items():
            i = self.joint_names.index(j)
            if not self.lower[i] - 1e-9 <= v <= self.upper[i] + 1e-9:
                raise ConfigError(f"hand {self.uid}: rest_pose.{j} = {v} is outside its limits "
                                  f"[{self.lower[i]:.4f}, {self.upper[i]:.4f}]")

    def _check_joints(self) -> None:
        d = self.description
        movable = self.urdf.movable_joints()
        actuated = [j.name for j in movable if j.mimic is None]
        if len(actuated) != d.dof:
            raise ConfigError(f"hand {self.uid}: dof is {d.dof} but {self.urdf_path} has {len(actuated)} "
                              f"actuated (movable, non-mimic) joints: {actuated}")
        missing, extra = sorted(set(actuated) - set(d.joints)), sorted(set(d.joints) - set(actuated))
        if missing or extra:
            raise ConfigError(f"hand {self.uid}: joints do not match the URDF's actuated joints; "
                              f"not listed: {missing}, not actuated in the URDF: {extra}")
        self.joint_names: list[str] = list(d.joints)
        self.mimic: list[MimicJoint] = [MimicJoint(j.name, j.mimic.leader, j.mimic.multiplier, j.mimic.offset)
                                        for j in movable if j.mimic is not None]
        lower, upper = [], []
        for name in self.joint_names:
            j = self.urdf.joints[name]
            lo, hi = (j.lower, j.upper) if j.type != "continuous" else (-np.pi, np.pi)
            for mj in self.mimic:
                if mj.leader != name or mj.multiplier == 0:
                    continue
                f = self.urdf.joints[mj.follower]
                if f.type == "continuous":
                    continue
                a, b = sorted(((f.lower - mj.offset) / mj.multiplier, (f.upper - mj.offset) / mj.multiplier))
                lo, hi = max(lo, a), min(hi, b)
            if lo > hi:
                raise AssetError(f"{self.urdf_path}: joint {name!r}: no value keeps its mimic followers "
                                 f"inside their limits")
            lower.append(lo)
            upper.append(hi)
        self.lower = np.array(lower)  # [dof] effective limits (rad or m)
        self.upper = np.array(upper)

    @property
    def dof(self) -> int:
        return self.description.dof

    def full_joint_values(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Actuated q [..., dof] -> every movable joint's value by name, mimic followers included."""
        q = np.asarray(q, dtype=np.float64)
        out = {n: q[..., i] for i, n in enumerate(self.joint_names)}
        for mj in self.mimic:
            out[mj.follower] = mj.multiplier * out[mj.leader] + mj.offset
        return out

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def sample_q(self, n: int, seed: int = 0) -> np.ndarray:
        """n joint configurations uniform inside the effective limits: [n, dof]."""
        rng = np.random.default_rng(seed)
        return rng.uniform(self.lower, self.upper, size=(n, self.dof))

    @functools.lru_cache(maxsize=8)
    def kinematics(self, device: str = "cpu", dtype: str = "float32"):
        """HandKinematics (pytorch-kinematics chain + particles) on a device; cached."""
        from crosshand.robots.kinematics import HandKinematics

        return HandKinematics(self, device=device, dtype=dtype)

    @functools.lru_cache(maxsize=2)
    def particles(self):
        """HandParticles sampled once per description (cached on disk by content hash)."""
        from crosshand.robots.particles import sample_hand_particles

        return sample_hand_particles(self)

    @functools.lru_cache(maxsize=1)
    def primitives(self):
        """name -> Primitive (crosshand.robots.primitives), from the description's maps."""
        from crosshand.robots.primitives import build_primitives

        return build_primitives(self)

    def __repr__(self) -> str:
        return f"Hand({self.uid!r}, dof={self.dof}, urdf={self.urdf_path.name})"
