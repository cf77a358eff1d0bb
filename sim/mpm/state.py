"""MPMState: the changing state of B batched scenes, as numpy arrays (the static model lives apart).

Scenes may hold different particle counts: every scene is padded to N particles and `active` marks
the real ones (padding particles are skipped by every kernel). Round-trips exactly through
`Solver.get_state()` / `Solver.set_state()` and `save()` / `load()` (npz).
"""
from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from crosshand.core.errors import SchemaError

STATE_VERSION = 2  # 2: x0 and particle_param (version 1 files load with their defaults)

# name -> (dtype, trailing shape)
_LAYOUT: dict[str, tuple[type, tuple[int, ...]]] = {
    "x": (np.float32, (3,)),          # position [m]
    "v": (np.float32, (3,)),          # velocity [m/s]
    "C": (np.float32, (3, 3)),        # APIC affine velocity matrix (~ grad v) [1/s]
    "F": (np.float32, (3, 3)),        # elastic deformation gradient [-]
    "Jp": (np.float32, ()),           # the material's scalar plastic state (see Material.JP_MEANING)
    "material": (np.int32, ()),       # index into the solver's material names
    "vol": (np.float32, ()),          # rest volume V0 [m^3]; mass = material density * V0
    "active": (np.bool_, ()),         # False for padding
    "x0": (np.float32, (3,)),         # position when the state was built [m] (a material input)
    "particle_param": (np.float32, ()),  # per-particle parameter the material defines (a material input)
}
# fields a state may be built without: their defaults (x0: the current x; particle_param: 0)
OPTIONAL = ("x0", "particle_param")


@dataclass
class MPMState:
    x: np.ndarray         # [B, N, 3] float32
    v: np.ndarray         # [B, N, 3] float32
    C: np.ndarray         # [B, N, 3, 3] float32
    F: np.ndarray         # [B, N, 3, 3] float32
    Jp: np.ndarray        # [B, N] float32
    material: np.ndarray  # [B, N] int32
    vol: np.ndarray       # [B, N] float32
    active: np.ndarray    # [B, N] bool
    time: float = 0.0     # simulated time [s]
    substep: int = 0      # substeps taken
    x0: np.ndarray | None = None              # [B, N, 3] float32; None: a copy of x
    particle_param: np.ndarray | None = None  # [B, N] float32; None: 0

    def __post_init__(self) -> None:
        if self.x0 is None:
            self.x0 = np.array(self.x, dtype=np.float32, copy=True)
        if self.particle_param is None:
            self.particle_param = np.zeros(np.shape(self.x)[:2], np.float32)
        for name, (dtype, _) in _LAYOUT.items():
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=dtype))
        self.validate()

    @property
    def batch(self) -> int:
        return self.x.shape[0]

    @property
    def n_particles(self) -> int:
        """N, the padded particle count per scene."""
        return self.x.shape[1]

    def counts(self) -> np.ndarray:
        """[B] active particles per scene."""
        return self.active.sum(axis=1)

    def validate(self) -> None:
        if self.x.ndim != 3 or self.x.shape[2] != 3:
            raise SchemaError(f"MPMState.x must be [B, N, 3], got {self.x.shape}")
        B, N = self.x.shape[:2]
        for name, (_, tail) in _LAYOUT.items():
            shape = getattr(self, name).shape
            if shape != (B, N) + tail:
                raise SchemaError(f"MPMState.{name} must have shape {(B, N) + tail}, got {shape}")

    def copy(self) -> "MPMState":
        return MPMState(**{f.name: (np.copy(getattr(self, f.name)) if f.name in _LAYOUT else getattr(self, f.name))
                           for f in fields(self)})

    def scene(self, b: int) -> "MPMState":
        """Scene b alone, as a B = 1 state (padding kept)."""
        return MPMState(**{n: getattr(self, n)[b:b + 1] for n in _LAYOUT}, time=self.time, substep=self.substep)

    def active_x(self, b: int) -> np.ndarray:
        """[n_b, 3] positions of the real particles of scene b."""
        return self.x[b][self.active[b]]

    @staticmethod
    def stack(states: list["MPMState"]) -> "MPMState":
        """Concatenate along the scene axis, padding every scene to the largest N."""
        if not states:
            raise ValueError("MPMState.stack needs at least one state")
        n = max(s.n_particles for s in states)
        out = {}
        for name, (dtype, tail) in _LAYOUT.items():
            parts = []
            for s in states:
                a = getattr(s, name)
                pad = np.zeros((a.shape[0], n - a.shape[1]) + tail, dtype=dtype)
                if name == "F":
                    pad[...] = np.eye(3, dtype=dtype)
                parts.append(np.concatenate([a, pad], axis=1))
            out[name] = np.concatenate(parts, axis=0)
        return MPMState(**out, time=states[0].time, substep=states[0].substep)

    def save(self, path: str | os.PathLike) -> Path:
        """Write an npz atomically (crosshand.core.atomic: temporary file, fsync, rename)."""
        from crosshand.core.atomic import atomic_path

        p = Path(path)
        with atomic_path(p) as tmp, open(tmp, "wb") as f:
            np.savez(f, version=np.int64(STATE_VERSION), time=np.float64(self.time),
                     substep=np.int64(self.substep), **{n: getattr(self, n) for n in _LAYOUT})
        return p

    @staticmethod
    def load(path: str | os.PathLike) -> "MPMState":
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:  # plain arrays only: never unpickle a data file
                version = int(z["version"]) if "version" in z else None
                if version not in (1, STATE_VERSION):
                    raise SchemaError(f"{p}: MPM state version {version}, this code reads 1 and {STATE_VERSION}")
                missing = [n for n in _LAYOUT if n not in z and not (version == 1 and n in OPTIONAL)]
                if missing:
                    raise SchemaError(f"{p}: MPM state lacks {', '.join(missing)}")
                arrays = {n: z[n] for n in _LAYOUT if n in z}
                return MPMState(**arrays, time=float(z["time"]), substep=int(z["substep"]))
        except FileNotFoundError:
            raise SchemaError(f"MPM state file not found: {p}") from None
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
            if isinstance(e, SchemaError):
                raise
            raise SchemaError(f"{p}: not a readable MPM state npz ({e})") from None
