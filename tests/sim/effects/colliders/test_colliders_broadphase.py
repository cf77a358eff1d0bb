"""The colliders' broad phase: each (scene, shape) swept sphere holds every point within the
shape's bound of its origin at every alpha of the step, in both motion modes, across windows that
span several steps; inactive shapes never pass."""
import numpy as np

from crosshand.sim.effects.colliders import motion as M


def _origin(packed: np.ndarray, alpha: float) -> np.ndarray:
    """The kernels' `_position` formula in float64: [B, S, 3] at fraction alpha of the step."""
    p = packed.astype(np.float64)
    p0, p1 = p[..., M.P0:M.P0 + 3], p[..., M.P1:M.P1 + 3]
    lam = np.minimum(p[..., M.LAM0] + alpha * p[..., M.RATE], 1.0)[..., None]
    window = (p[..., M.MODE] == M.WINDOW)[..., None]
    return np.where(window, (1 - lam) * p0 + lam * p1, p0 + alpha * p[..., M.TSTEP:M.TSTEP + 1] * p[..., M.V:M.V + 3])


def test_swept_spheres_cover_the_whole_step():
    rng = np.random.default_rng(4)
    B, S = 3, 4
    table = M.MotionTable(B, rng.normal(scale=0.05, size=(S, 3)), np.tile([1.0, 0, 0, 0], (S, 1)),
                          np.full(S, 0.5), np.array([True, True, True, False]), [f"s{i}" for i in range(S)], "test")
    bound = np.array([0.01, 0.002, 0.03, 0.02])
    end = rng.normal(scale=0.05, size=(B, 2, 3))
    q_end = rng.normal(size=(B, 2, 4))
    q_end /= np.linalg.norm(q_end, axis=-1, keepdims=True)
    table.set_motion(end, q_end, 3 * 0.0025, shapes=[0, 1])  # a window over three steps
    table.set_velocity(rng.normal(scale=0.3, size=(B, 3)), rng.normal(size=(B, 3)), shapes=[2])
    moved = 0.0
    for _ in range(4):  # the window's three steps and one step holding the end pose
        packed = table.pack(0.0025)
        sph = table.swept_spheres(packed, bound)
        assert np.all(sph[:, 3, 3] == -1.0)  # inactive: no point is near
        c, r = sph[..., :3].astype(np.float64), np.sqrt(np.maximum(sph[..., 3], 0.0))
        for alpha in np.linspace(0.0, 1.0, 41):
            o = _origin(packed, alpha)
            assert np.all(np.linalg.norm(o - c, axis=-1)[:, :3] + bound[:3] <= r[:, :3])
        moved = max(moved, np.abs(_origin(packed, 1.0) - _origin(packed, 0.0))[:, :3].max())
        table.advance(0.0025)
    assert moved > 0.005  # the shapes did move well beyond their smallest bound


def test_group_spheres_enclose_their_active_members():
    rng = np.random.default_rng(5)
    B, S = 2, 7
    spheres = np.zeros((B, S, 4), np.float32)
    spheres[..., :3] = rng.normal(scale=0.05, size=(B, S, 3))
    spheres[..., 3] = rng.uniform(0.001, 0.02, size=(B, S)) ** 2
    spheres[0, 2, 3] = -1.0       # an inactive member of group 0 in scene 0 is left out
    spheres[:, 5:, 3] = -1.0      # group 2 has no active member
    starts = np.array([0, 3, 5])
    g = M.enclosing_spheres(spheres, starts)
    assert g.shape == (B, 3, 4) and np.all(g[:, 2, 3] == -1.0)
    for b in range(B):
        for k, (lo, hi) in enumerate(zip(starts, [3, 5, 7])):
            for s in range(lo, hi):
                if spheres[b, s, 3] < 0:
                    continue
                gap = np.linalg.norm(spheres[b, s, :3].astype(float) - g[b, k, :3]) + np.sqrt(spheres[b, s, 3])
                assert gap <= np.sqrt(g[b, k, 3])
    # the inactive shape does not widen its group: scene 0's group 0 sphere is no larger than needed
    far = spheres.copy()
    far[0, 2, :3] = 10.0
    assert np.allclose(M.enclosing_spheres(far, starts)[0, 0], g[0, 0])
