"""The Taichi solver against a NumPy MLS-MPM written here (float64), on the lab model: same
quadratic B-splines, MLS/APIC transfer, fixed-corotated and von Mises (Hencky) materials, gravity.
Plus the exact conservation laws of the transfer: P2G mass, linear momentum in free flight."""
import numpy as np
import pytest

from crosshand.sim.mpm.testing import LAB_N, lab_config

# --------------------------------------------------------------------------- NumPy reference


def _lame(E, nu):
    return E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))


def _corotated_tau(F, E, nu):
    mu, la = _lame(E, nu)
    U, S, Vt = np.linalg.svd(F)
    R = U @ Vt
    J = np.linalg.det(F)
    return 2 * mu * (F - R) @ F.T + la * J * (J - 1) * np.eye(3)


def _von_mises(F, eps_p, E, nu, sigma_y, H):
    mu, la = _lame(E, nu)
    U, S, Vt = np.linalg.svd(F)
    eps = np.log(S)
    dev = eps - eps.sum() / 3
    f = 2 * mu * np.linalg.norm(dev) - np.sqrt(2 / 3) * (sigma_y + H * eps_p)
    if f > 0:
        dgamma = f / (2 * mu + 2 / 3 * H)
        eps = eps - dgamma * dev / np.linalg.norm(dev)
        eps_p = eps_p + np.sqrt(2 / 3) * dgamma
    tau = U @ np.diag(2 * mu * eps + la * eps.sum()) @ U.T
    return U @ np.diag(np.exp(eps)) @ Vt, eps_p, tau


def reference_substep(s, mats, g, dx, res, dt):
    """One MLS-MPM substep; s: dict of float64 arrays x, v, C, F, Jp, material, vol (one scene)."""
    inv_dx = 1 / dx
    gm = np.zeros((res,) * 3)
    gmv = np.zeros((res,) * 3 + (3,))
    n = len(s["x"])
    offs = np.array([(i, j, k) for i in range(3) for j in range(3) for k in range(3)])
    new = {k: v.copy() for k, v in s.items()}
    stencils = []
    for p in range(n):
        fx = s["x"][p] * inv_dx
        base = np.floor(fx - 0.5).astype(int)
        fr = fx - base
        w = np.array([0.5 * (1.5 - fr) ** 2, 0.75 - (fr - 1) ** 2, 0.5 * (fr - 0.5) ** 2])
        stencils.append((base, fr, w))
        Ft = (np.eye(3) + dt * s["C"][p]) @ s["F"][p]
        m = mats[int(s["material"][p])]
        if m["kind"] == "fixed_corotated":
            Fn, Jpn, tau = Ft, s["Jp"][p], _corotated_tau(Ft, m["E"], m["nu"])
        else:
            Fn, Jpn, tau = _von_mises(Ft, s["Jp"][p], m["E"], m["nu"], m["yield_stress"], m["hardening"])
        new["F"][p], new["Jp"][p] = Fn, Jpn
        mass = m["density"] * s["vol"][p]
        affine = -dt * s["vol"][p] * 4 * inv_dx ** 2 * tau + mass * s["C"][p]
        for o in offs:
            weight = w[o[0], 0] * w[o[1], 1] * w[o[2], 2]
            dpos = (o - fr) * dx
            node = tuple(base + o)
            gmv[node] += weight * (mass * s["v"][p] + affine @ dpos)
            gm[node] += weight * mass
    gv = np.where(gm[..., None] > 0, gmv / np.maximum(gm, 1e-300)[..., None], 0.0)
    gv[gm > 0] += dt * g
    for p in range(n):
        base, fr, w = stencils[p]
        v = np.zeros(3)
        C = np.zeros((3, 3))
        for o in offs:
            weight = w[o[0], 0] * w[o[1], 1] * w[o[2], 2]
            gvi = gv[tuple(base + o)]
            v += weight * gvi
            C += 4 * inv_dx * weight * np.outer(gvi, o - fr)
        new["v"][p], new["C"][p] = v, C
        new["x"][p] = s["x"][p] + dt * v
    return new, gm

# --------------------------------------------------------------------------- tests


def _excited_state(solver, rng, n=64):
    """n particles in a small cube, half elastic half plasticine, with random v, C and a strained F
    (strong enough that the plasticine yields in the first substep)."""
    st = solver.empty_state()
    side = round(n ** (1 / 3))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    st.x[0, :n] = 0.10 + grid * 0.005 + rng.uniform(-1e-3, 1e-3, (n, 3))
    st.v[0, :n] = rng.normal(0, 0.1, (n, 3))
    st.C[0, :n] = rng.normal(0, 2.0, (n, 3, 3))
    st.F[0, :n] = np.eye(3) + rng.normal(0, 0.05, (n, 3, 3))
    st.material[0, :n] = np.arange(n) % 2
    st.Jp[0, :n] = np.where(st.material[0, :n] == 1, 0.0, 1.0)
    st.vol[0, :n] = 0.005 ** 3
    st.active[0, :n] = True
    return st


@pytest.fixture(scope="module")
def lab(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    return Solver(lab_config(), batch=1, n_particles=LAB_N)


def _only_gravity(solver):
    for name in solver.effects:
        solver.set_active(name, name == "gravity")


def test_parity_with_numpy_reference(lab):
    rng = np.random.default_rng(3)
    _only_gravity(lab)
    st = _excited_state(lab, rng)
    lab.set_state(st)
    n = 64
    cfg = lab.config
    mats = [dict(kind="fixed_corotated", **{k: float(lab.get_param(f"elastic.{k}")[0]) for k in ("density", "E", "nu")}),
            dict(kind="von_mises", **{k: float(lab.get_param(f"plasticine.{k}")[0])
                                      for k in ("density", "E", "nu", "yield_stress", "hardening")})]
    ref = {k: getattr(st, k)[0, :n].astype(np.float64) for k in ("x", "v", "C", "F", "Jp", "material", "vol")}
    g = np.array([0.0, 0.0, -9.81])
    for _ in range(3):
        ref, gm = reference_substep(ref, mats, g, cfg.grid.dx, cfg.grid.res[0], cfg.dt)
    lab.step(3)
    out = lab.get_state()
    assert ref["Jp"][1::2].max() > 1e-3, "the reference plasticine should have yielded (test setup)"
    # float32 vs float64: x, F, Jp agree to ~1e-7..1e-6; v and C carry the stress, whose float32
    # round-off (F - R, log of singular values near 1) gives ~5e-6 per substep relative to max |v|
    for k, tol in (("x", 1e-5), ("F", 1e-5), ("Jp", 1e-5), ("v", 3e-5), ("C", 3e-5)):
        got, want = getattr(out, k)[0, :n], ref[k]
        scale = np.abs(want).max()
        err = np.abs(got - want).max() / scale
        assert err < tol, f"{k}: max error {err:.2e} relative to max |{k}| = {scale:.3g}"
    np.testing.assert_allclose(lab.grid_mass()[0], gm, rtol=1e-4, atol=1e-6 * gm.max())


def test_p2g_mass_is_conserved_exactly(lab):
    rng = np.random.default_rng(4)
    _only_gravity(lab)
    lab.set_state(_excited_state(lab, rng))
    lab.step(1)  # the grid keeps the node masses of the last P2G
    particle_mass = lab.particle_mass().sum()
    grid = lab.grid_mass().astype(np.float64).sum()
    assert grid == pytest.approx(particle_mass, rel=2e-6)  # float32 accumulation is the only error


def test_linear_momentum_is_conserved_in_free_flight(lab):
    rng = np.random.default_rng(5)
    for name in lab.effects:
        lab.set_active(name, False)
    st = _excited_state(lab, rng)
    lab.set_state(st)
    m = lab.particle_mass()[0]
    p0 = (m[:, None] * st.v[0]).sum(0)
    lab.step(40)
    out = lab.get_state()
    p1 = (m[:, None] * out.v[0].astype(np.float64)).sum(0)
    scale = (m[:, None] * np.abs(st.v[0])).sum()
    assert np.abs(p1 - p0).max() < 1e-5 * scale, (p0, p1)
    # and the material did deform (stress forces were at work, not a trivial translation)
    assert np.abs(out.F[0, :64] - st.F[0, :64]).max() > 1e-3
