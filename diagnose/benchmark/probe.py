"""A two-finger probe hand and scripted action families for hidden-effect benchmarks.

Two vertical capsule fingers (`finger_a`, `finger_b`) over a dough on the table. Every episode
starts with `rest` frames of the fingers high above the dough (the static frames the noise floor is
estimated from), then one of the families, each exciting different effects:

    press           both fingers together down into the dough, hold, up         (yield, hardening)
    pinch           fingers either side, squeeze, open, up                       (yield, hand friction)
    push_slide      one finger low beside the dough, pushed across it           (floor friction)
    lift_release    squeeze, raise the fingers 1 cm, open                        (hand friction, hand adhesion)
    repeated_press  two presses in one place                                     (hardening)
and a speed factor (fast and slow strokes: rate-dependent yield, damping). Positions are of the
capsule centres, world frame, z up; the table is z = 0.

lift_release does not lift the dough (measured in session 12, docs/diagnose.md): at the model's
hand friction 0.5 the two capsules squeeze the soft dough (E 50 kPa, yield 2 kPa) from 8.2 to
6.5-6.8 mm centroid height and raise it by at most 0.9 mm, no bottom particle leaves the table by
1 mm; it lifts only with hand adhesion (~4 kPa). So it excites what acts between the fingers and
the dough while they rise (hand friction, hand adhesion), not gravity or floor adhesion; the name
is kept because the benchmark's dataset names and strength caches carry it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.diagnose.hand_proxy import LinkProxy, proxy_surface_points

FAMILIES = ("press", "pinch", "push_slide", "lift_release", "repeated_press")
FINGER_RADIUS = 0.006
FINGER_HALF_LENGTH = 0.012
LINKS = ["finger_a", "finger_b"]


@dataclass
class Dough:
    half: tuple[float, float]   # half size in x, y [m]
    height: float               # [m]

    def lattice(self, spacing: float) -> np.ndarray:
        hx, hy = self.half
        gx = np.arange(-hx + spacing / 2, hx, spacing)
        gy = np.arange(-hy + spacing / 2, hy, spacing)
        gz = np.arange(spacing / 2, self.height, spacing)
        return np.stack(np.meshgrid(gx, gy, gz, indexing="ij"), -1).reshape(-1, 3)


def _ramp(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    w = np.linspace(0.0, 1.0, n + 1)[1:, None, None]
    return a[None] + w * (b - a)[None]


def trajectory(family: str, dough: Dough, n_frames: int, rest: int, speed: float, rng: np.random.Generator) -> np.ndarray:
    """Finger centre positions [T, 2, 3] for one episode."""
    r, hl = FINGER_RADIUS, FINGER_HALF_LENGTH
    top = dough.height
    tip = hl + r                                   # centre above the tip
    high = top + tip + 0.022   # well clear of the object: the rest frames are static
    hx = dough.half[0]
    jitter = rng.uniform(-0.002, 0.002, size=2)
    if family in ("press", "repeated_press"):
        depth = rng.uniform(0.3, 0.45) * top
        start = np.array([[-r - 0.0005, jitter[1], high], [r + 0.0005, jitter[1], high]])
        start[:, 0] += jitter[0]
        down = start.copy()
        down[:, 2] = top - depth + tip
        keys = [start, down, down, start]
        if family == "repeated_press":
            down2 = down.copy()
            down2[:, 2] -= 0.15 * top
            keys = [start, down, start, down2, start]
    elif family in ("pinch", "lift_release"):
        z = 0.5 * top + tip - 0.6 * top
        z = max(z, tip * 0.5 + 0.002)
        gap = hx + r + 0.001
        start = np.array([[-gap, jitter[1], high], [gap, jitter[1], high]])
        low = start.copy()
        low[:, 2] = 0.45 * top + hl
        squeeze = low.copy()
        squeeze[:, 0] *= (hx * rng.uniform(0.55, 0.7) + r) / gap
        if family == "pinch":
            keys = [start, low, squeeze, low, start]
        else:
            lifted = squeeze.copy()
            lifted[:, 2] += 0.01
            keys = [start, low, squeeze, lifted, lifted * np.array([1.25, 1.0, 1.0]), start]
    elif family == "push_slide":
        side = -hx - r - 0.001
        z = hl + r * 0.5 + 0.002
        start = np.array([[side, -0.004 + jitter[1], high], [side, 0.008 + jitter[1], high]])
        low = start.copy()
        low[:, 2] = z
        pushed = low.copy()
        pushed[:, 0] += rng.uniform(0.012, 0.018)
        keys = [start, low, pushed, pushed + np.array([0.0, 0.0, 0.0]), start]
    else:
        raise ValueError(f"unknown action family {family!r}; families: {', '.join(FAMILIES)}")
    moving = n_frames - rest
    seg = len(keys) - 1
    base = max(1, int(round(moving / seg / speed)))
    frames = [np.repeat(keys[0][None], rest, axis=0)]
    for a, b in zip(keys[:-1], keys[1:]):
        frames.append(_ramp(a, b, base))
    out = np.concatenate(frames)
    if len(out) < n_frames:
        out = np.concatenate([out, np.repeat(out[-1:], n_frames - len(out), axis=0)])
    return out[:n_frames]


def finger_proxy(name: str) -> LinkProxy:
    return LinkProxy(name, "capsule", (0.0, 0.0, 0.0), FINGER_RADIUS, FINGER_HALF_LENGTH, np.zeros(3), np.eye(3))


def hand_particles(centres: np.ndarray, spacing: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """Hand particles [T, Ne, 3] and link ids [Ne] of the fingers at centres [T, 2, 3]."""
    local = proxy_surface_points(finger_proxy("f"), spacing)
    pts = np.concatenate([centres[:, k, None, :] + local[None] for k in range(centres.shape[1])], axis=1)
    ids = np.repeat(np.arange(centres.shape[1]), len(local)).astype(np.int32)
    return pts, ids
