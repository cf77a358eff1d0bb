"""Procedural random hands: seed -> HandSpec, deterministic (numpy Generator seeded by the seed).

A hand is a rounded palm with 2-5 fingers: 1-5 along the palm's distal edge and, with probability
`thumb_probability`, an opposable thumb on the radial side of the palm's volar surface (its pad
pronated towards the fingers, as in the human model). Each finger has 2-4 phalanges with
decreasing lengths, a uni- or biaxial base joint, flexion axes twisted by a few degrees about the
segment (fingers that curl slightly sideways) and limits drawn inside anatomical/robotic ranges.
Fingers sit in equal slots across the palm breadth, narrower than their slot and fanned outward,
so they never touch at rest; a candidate that still touches (thumb over a finger, a base segment
sweeping into the palm) is rejected and redrawn from the same generator, which keeps the result
a pure function of (seed, config).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.robots.procedural.spec import FingerSpec, HandSpec, JointSpec, PalmSpec, SegmentSpec
from crosshand.robots.urdf_writer import matrix_to_rpy

DEG = math.pi / 180.0
MAX_ATTEMPTS = 64
GAP = 0.003          # m, rest clearance built into the layout (palm to base joints, thumb to palm)


@dataclass
class ProceduralHandConfig:
    """Ranges the random hands are drawn from. Lengths in m, angles in degrees."""
    min_fingers: int = 2                 # total, thumb included
    max_fingers: int = 5
    min_phalanges: int = 2               # per finger (the thumb's metacarpal counts as one)
    max_phalanges: int = 4
    thumb_probability: float = 0.7       # chance of an opposable thumb
    biaxial_probability: float = 0.6     # chance a finger's base joint also abducts
    palm_length: list[float] = field(default_factory=lambda: [0.06, 0.12])
    palm_breadth: list[float] = field(default_factory=lambda: [0.05, 0.11])
    palm_thickness: list[float] = field(default_factory=lambda: [0.018, 0.034])
    finger_length: list[float] = field(default_factory=lambda: [0.6, 1.3])   # x palm length
    finger_fill: list[float] = field(default_factory=lambda: [0.55, 0.85])   # breadth / slot width
    max_axis_twist: float = 8.0          # deg, flexion axis rotation about the segment
    density: float = 1100.0              # kg/m^3

    def validate(self) -> None:
        def bad(msg: str) -> ConfigError:
            return ConfigError(f"procedural hand config: {msg}")

        for lo, hi, a, b in (("min_fingers", "max_fingers", 2, 5), ("min_phalanges", "max_phalanges", 2, 4)):
            vlo, vhi = getattr(self, lo), getattr(self, hi)
            for n, v in ((lo, vlo), (hi, vhi)):
                if not isinstance(v, int) or isinstance(v, bool) or not a <= v <= b:
                    raise bad(f"{n} = {v!r} must be an integer in [{a}, {b}]")
            if vlo > vhi:
                raise bad(f"{lo} = {vlo} exceeds {hi} = {vhi}")
        for n in ("thumb_probability", "biaxial_probability"):
            v = getattr(self, n)
            if not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise bad(f"{n} = {v!r} must be a probability in [0, 1]")
        limits = {"palm_length": (0.02, 0.3), "palm_breadth": (0.02, 0.3), "palm_thickness": (0.005, 0.08),
                  "finger_length": (0.2, 3.0), "finger_fill": (0.2, 0.95)}
        for n, (a, b) in limits.items():
            v = getattr(self, n)
            if (not isinstance(v, (list, tuple)) or len(v) != 2
                    or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)):
                raise bad(f"{n} = {v!r} must be a range [low, high]")
            if not a <= v[0] <= v[1] <= b:
                raise bad(f"{n} = {list(v)} must satisfy {a} <= low <= high <= {b}")
        if self.palm_thickness[1] >= self.palm_breadth[0]:
            raise bad(f"palm_thickness {self.palm_thickness} must stay below palm_breadth {self.palm_breadth}")
        if not 0.0 <= self.max_axis_twist <= 30.0:
            raise bad(f"max_axis_twist = {self.max_axis_twist} deg must be in [0, 30]")
        if not 200.0 <= self.density <= 5000.0:
            raise bad(f"density = {self.density} kg/m^3 must be in [200, 5000]")

    def as_dict(self) -> dict:
        return {f.name: (list(map(float, v)) if isinstance(v := getattr(self, f.name), list) else v)
                for f in fields(self)}


def _u(rng: np.random.Generator, r) -> float:
    return float(rng.uniform(r[0], r[1]))


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _segment_lengths(rng: np.random.Generator, total: float, n: int) -> list[float]:
    """n lengths summing to `total`, non-increasing distally (phalanges shorten towards the tip)."""
    w = np.sort(rng.uniform(0.6, 1.4, n) * (0.8 ** np.arange(n)))[::-1]
    return list(total * w / w.sum())


def _axes(rng: np.random.Generator, max_twist: float) -> tuple[tuple, tuple]:
    """Flexion (about ~y) and abduction (about ~x) axes, twisted together about the segment z."""
    R = _rot_z(float(rng.uniform(-max_twist, max_twist)) * DEG)
    return tuple(float(v) for v in R[:, 1]), tuple(float(v) for v in R[:, 0])


def _finger(rng, cfg, name: str, n_seg: int, total: float, breadth: float, depth_ratio: float,
            base_xyz, base_R: np.ndarray, thumb: bool) -> FingerSpec:
    # Each segment at least 1.3 widths long, so non-adjacent segments' caps stay apart.
    lengths = [max(L, 1.3 * breadth * 0.9 ** k) for k, L in enumerate(_segment_lengths(rng, total, n_seg))]
    segs = []
    for k, L in enumerate(lengths):
        flex_axis, abd_axis = _axes(rng, cfg.max_axis_twist)
        b = breadth * (0.9 ** k)
        if k == 0:
            flex = JointSpec(f"{name}_j0_flex", flex_axis, -float(rng.uniform(0, 30)) * DEG,
                             float(rng.uniform(60, 100)) * DEG)
            joints = [flex]
            if thumb or rng.random() < cfg.biaxial_probability:
                lim = float(rng.uniform(10, 25)) * DEG
                if thumb:   # palmar abduction of the thumb closes it (axis -x as in the human hand)
                    joints = [JointSpec(f"{name}_j0_abd", tuple(-v for v in abd_axis), -lim / 2, 2 * lim,
                                        kind="flex"), flex]
                else:
                    joints = [JointSpec(f"{name}_j0_abd", abd_axis, -lim, lim, kind="abd"), flex]
        else:
            joints = [JointSpec(f"{name}_j{k}", flex_axis, -float(rng.uniform(0, 15)) * DEG,
                                float(rng.uniform(50, 100)) * DEG)]
        segs.append(SegmentSpec(f"{name}_seg{k}", L, b, depth_ratio * b, joints, float(rng.uniform(0.85, 1.0))))
    return FingerSpec(name, thumb, tuple(float(v) for v in base_xyz),
                      tuple(float(v) for v in matrix_to_rpy(base_R)), segs)


def _draw(rng: np.random.Generator, cfg: ProceduralHandConfig, seed: int) -> HandSpec:
    L, B, T = _u(rng, cfg.palm_length), _u(rng, cfg.palm_breadth), _u(rng, cfg.palm_thickness)
    rp = T / 2                                       # palm edge radius: half its thickness
    n_total = int(rng.integers(cfg.min_fingers, cfg.max_fingers + 1))
    has_thumb = bool(rng.random() < cfg.thumb_probability)
    n_edge = n_total - 1 if has_thumb else n_total
    slot = B / n_edge
    depth_ratio = float(rng.uniform(0.75, 1.0))
    curvature = float(rng.uniform(0.0, 0.2))         # outer fingers sit this much (x L) proximal
    spread = float(rng.uniform(0.0, 6.0)) * DEG      # fan angle step between neighbours
    fingers, palm_pts = [], []
    for i in range(n_edge):
        y = B / 2 - slot * (i + 0.5)                 # radial (+y) first
        u = y / (B / 2) if n_edge > 1 else 0.0
        z = L * (1.0 - curvature * u * u)
        breadth = min(0.03, max(0.006, _u(rng, cfg.finger_fill) * slot))
        fan = spread * u * (n_edge - 1) / 2          # outer fingers fan outward, never inward
        n_seg = int(rng.integers(cfg.min_phalanges, cfg.max_phalanges + 1))
        total = _u(rng, cfg.finger_length) * L
        fingers.append(_finger(rng, cfg, f"finger{i + 1}", n_seg, total, breadth, depth_ratio,
                               (0.0, y, z), _rot_x(-fan), thumb=False))
        y_palm = float(np.clip(y, -(B / 2 - rp), B / 2 - rp))
        palm_pts.append((0.0, y_palm, z - breadth / 2 - rp - GAP))
    # Palm corners: the distal row's outer points widened to the full breadth, and the wrist row.
    palm_pts.append((0.0, B / 2 - rp, palm_pts[0][2]))
    palm_pts.append((0.0, -(B / 2 - rp), palm_pts[n_edge - 1][2]))
    wrist = _u(rng, (0.6, 0.95)) * B / 2 - rp
    wrist = max(wrist, 0.0)
    palm_pts += [(0.0, wrist, rp), (0.0, -wrist, rp)]
    if has_thumb:
        n_seg = int(rng.integers(cfg.min_phalanges, cfg.max_phalanges + 1))
        breadth = min(0.03, max(0.008, _u(rng, cfg.finger_fill) * B / max(n_edge, 2)))
        a, b, c = _u(rng, (25, 60)) * DEG, _u(rng, (5, 30)) * DEG, _u(rng, (40, 90)) * DEG
        zt = np.array([math.sin(b), math.cos(b) * math.sin(a), math.cos(b) * math.cos(a)])
        x0 = np.array([1.0, 0.0, 0.0]) - zt[0] * zt
        x0 /= np.linalg.norm(x0)
        y0 = np.cross(zt, x0)
        xt = math.cos(c) * x0 - math.sin(c) * y0     # pad pronated towards the fingers (-y)
        R = np.stack([xt, np.cross(zt, xt), zt], axis=1)
        # On the volar surface (clear of the palm by its largest radius), radial, near the wrist.
        base = (rp + breadth / 2 + GAP, _u(rng, (0.2, 0.5)) * B, _u(rng, (0.1, 0.45)) * L)
        total = _u(rng, (0.6, 1.1)) * L
        fingers.insert(0, _finger(rng, cfg, "thumb", n_seg, total, breadth, depth_ratio, base, R, thumb=True))
    return HandSpec(f"procedural_{seed}", PalmSpec(palm_pts, rp), fingers, density=cfg.density,
                    extras={"generator": "procedural", "seed": seed, "config": cfg.as_dict()})


def procedural_hand_spec(seed: int, config: ProceduralHandConfig | None = None) -> HandSpec:
    """The hand of `seed` (a non-negative integer): same seed and config -> same spec."""
    from crosshand.robots.procedural.clearance import clearance_problems

    cfg = config or ProceduralHandConfig()
    cfg.validate()
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"procedural hand seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    problems: list[str] = []
    for _ in range(MAX_ATTEMPTS):
        spec = _draw(rng, cfg, int(seed))
        spec.validate()
        problems = clearance_problems(spec)
        if not problems:
            return spec
    raise ConfigError(f"procedural hand seed {seed}: no collision-free hand in {MAX_ATTEMPTS} draws with "
                      f"this config (last: {problems[0]}); widen the ranges")
