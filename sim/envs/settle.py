"""Bringing a freshly cut piece of material to rest before frame 0: dynamic relaxation with kinetic
damping, stopped by a drift criterion.

Why: a dough is cut from a lattice with its lowest particles half a spacing above the floor and
without load (no elastic sag). Released, it drops about a millimetre and rings; an undamped MPM
solid rings for a long time (APIC dissipates little), and a slow mode (a tall blob rocking on its
soft base, a few hertz) outlasts any fixed settle time that is cheap for a stiff cube. An episode
that started before the dough was at rest would record motion that no action caused.

Kinetic damping (the classic dynamic-relaxation stop, Cundall's): the material moves freely under
gravity; every `check` substeps the kinetic energy sum(m |v|^2) of each scene is read, and when it
has fallen since the last reading (the scene just passed the energy's peak, i.e. the potential
energy's minimum along the current motion) the scene's velocities v and affine velocities C are
zeroed. Each zeroing removes the kinetic energy at its largest, so every mode loses most of its
energy within half its period, the slow ones too, where a viscous drag tuned for the fast modes
overdamps the slow ones into a creep (measured, bench/settle.py: a drag of 200/s left a blob still
creeping after 0.55 s; kinetic damping settled it in 0.3 s). It needs no effect in the solver and
no parameter to tune per shape.

The criterion is the one an episode sees: from rest (v = C = 0), with the hand's colliders off, no
particle of the scene moves more than `drift` in any of the next `check_frames` frames. After every
frame of relaxation whose largest displacement is below `drift`, the scene is zeroed and
`check_frames` free frames (no zeroing) are run from that state as the check; if every one passes,
the state at the check's start is the scene's settled state (kept aside: a scene's result never
depends on the other scenes of the batch, which go on relaxing), else the scene relaxes on from
where the check left it. Why more than one frame: a body at rest on an unstable equilibrium (a
blob on its curved underside at the turn of a roll) moves little in the first frame from rest and
then accelerates (measured on the tiny preset: 4.8, 13.4, 21.2 um in frames 1-3; under a uniform
acceleration frame k moves 2k - 1 times as far as the first), so a check of one frame would pass it
and one of two frames still passes 3.2, 9.0, 12.9 um.
At the cap (`max_substeps`, whole frames) the scenes not settled are reported with the drift they
had left.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the per-scene arrays relaxation changes (the others, material, vol, active, x0, particle_param, do not)
_MOVING = ("x", "v", "C", "F", "Jp")


@dataclass
class SettleReport:
    """What one settle did: substeps run (every scene together), per scene whether the criterion
    held, the drift [m] (settled: the largest displacement in the check's frames; not settled: in its
    last frame, or in its unfinished check), and how often each scene's velocities were zeroed."""

    substeps: int = 0
    settled: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))    # [B]
    drift: np.ndarray = field(default_factory=lambda: np.zeros(0))            # [B] m
    zeroings: np.ndarray = field(default_factory=lambda: np.zeros(0, int))    # [B]


def _zero_velocities(solver, scenes: np.ndarray) -> None:
    """v = C = 0 for the scenes in the [B] mask (every particle: padding holds zeros anyway)."""
    if not scenes.any():
        return
    v, C = solver.P.v.to_numpy(), solver.P.C.to_numpy()
    v[scenes] = 0.0
    C[scenes] = 0.0
    solver.P.v.from_numpy(v)
    solver.P.C.from_numpy(C)


def _max_displacement(a: np.ndarray, b: np.ndarray, active: np.ndarray) -> np.ndarray:
    """[B] largest |b - a| component over each scene's active particles (0 for a scene with none)."""
    d = np.where(active[..., None], np.abs(b - a), 0.0)
    return d.reshape(len(d), -1).max(axis=1)


def relax(solver, frame_substeps: int, check_substeps: int, drift: float, max_substeps: int,
          check_frames: int = 3) -> SettleReport:
    """Relax every scene of `solver` (the caller switches colliders off) until it passes the drift
    criterion or `max_substeps` (rounded up to whole frames) have run; leaves each settled scene in
    its settled state and every scene at v = C = 0. See the module's docstring."""
    B = solver.batch
    frame = max(1, int(frame_substeps))
    check = max(1, min(int(check_substeps), frame))
    start = solver.get_state()
    active = start.active
    mass = np.where(active, start.vol, 0.0).astype(np.float64)  # KE's weights: one density per dough, so
    # the rest volume orders the energies as the mass does (only the peak's timing is used)
    report = SettleReport(settled=np.zeros(B, bool), drift=np.full(B, np.inf), zeroings=np.zeros(B, int))
    kept: dict[int, dict[str, np.ndarray]] = {}
    checking = np.zeros(B, bool)     # this frame is a free check frame (from rest at its first)
    checked = np.zeros(B, int)       # check frames passed so far
    check_max = np.zeros(B)          # the largest displacement in the check so far [m]
    prev = np.full(B, -1.0)          # kinetic energy at the last reading (-1: none since the last zeroing)
    _zero_velocities(solver, np.ones(B, bool))
    while not report.settled.all() and report.substeps < max_substeps:
        x0 = solver.P.x.to_numpy()
        first = checking & (checked == 0)
        if first.any():
            snap = solver.get_state()
            for b in np.flatnonzero(first):
                kept[int(b)] = {k: getattr(snap, k)[b].copy() for k in _MOVING}
        done = 0
        while done < frame:
            n = min(check, frame - done)
            solver.step(n)
            done += n
            v = solver.P.v.to_numpy()
            ke = np.einsum("bn,bnk,bnk->b", mass, v, v)
            peak = (ke < prev) & ~checking & ~report.settled
            _zero_velocities(solver, peak)
            report.zeroings += peak
            prev = np.where(peak, -1.0, ke)
        report.substeps += frame
        moved = _max_displacement(x0, solver.P.x.to_numpy(), active)
        live = ~report.settled
        in_check = checking & live
        check_max = np.where(in_check, np.maximum(check_max, moved), 0.0)
        checked = np.where(in_check & (moved < drift), checked + 1, 0)
        newly = in_check & (checked >= check_frames)
        report.settled |= newly
        report.drift[live] = np.where(in_check, check_max, moved)[live]
        # a relaxing scene that moved less than `drift` this frame is checked from the next frame on, from
        # rest; a check goes on while its frames pass; a failed one relaxes on from where it stopped
        start_check = live & ~checking & (moved < drift)
        checking = (in_check & (checked > 0) & ~newly) | start_check
        _zero_velocities(solver, start_check)
        prev[checking] = -1.0
    if kept:
        st = solver.get_state()
        for b in np.flatnonzero(report.settled):
            for k in _MOVING:
                getattr(st, k)[b] = kept[int(b)][k]
        solver.set_state(st)
    _zero_velocities(solver, np.ones(B, bool))
    return report


def settle_plasticine(solver, config) -> SettleReport:
    """`relax` with the counts of a PlasticineConfig: frames of dt / mpm.dt substeps, kinetic-energy
    readings every dough.settle_check_time, the cap dough.settle_max_time rounded up to whole frames
    (0: nothing runs, every scene counts as settled)."""
    d, dt = config.dough, config.mpm.dt
    frame = int(round(config.dt / dt))
    cap = int(np.ceil(d.settle_max_time / dt / frame - 1e-9)) * frame
    if cap <= 0:
        return SettleReport(settled=np.ones(solver.batch, bool), drift=np.full(solver.batch, np.nan),
                            zeroings=np.zeros(solver.batch, int))
    return relax(solver, frame, max(1, int(round(d.settle_check_time / dt))), d.settle_drift, cap,
                 d.settle_check_frames)
