"""Long physics validations (`-m slow`): an elastic cube recovers its shape after a drop; a
plasticine cube pressed by a plate collider stays deformed with its volume preserved; frictionless
uniaxial compression of a von Mises block plateaus at the yield stress; a sand column's runout
follows the two-regime law of Lube et al. (2005); a collapsed sand column's deposit slope rises
with the friction angle up to 35 deg, and a quasi-static one stops near the model's plane-strain
angle."""
import numpy as np
import pytest

from crosshand.sim.effects import Boundary, Damping, Effect, Gravity
from crosshand.sim.materials import DruckerPrager, FixedCorotated, VonMises
from crosshand.sim.mpm.config import GridConfig, SolverConfig
from crosshand.sim.mpm.testing import block_state
from crosshand.core.paths import REPO_ROOT

pytestmark = pytest.mark.slow


def _colliders():
    if "colliders" not in Effect.get_known_choices():
        pytest.skip("the colliders effect (crosshand.sim.effects.colliders) is not available")
    from crosshand.sim.effects.colliders import Colliders

    return Colliders


def _procrustes_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance between point sets after removing translation and the best rotation."""
    a0, b0 = a - a.mean(0), b - b.mean(0)
    U, _, Vt = np.linalg.svd(b0.T @ a0)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return float(np.sqrt(((a0 @ R.T - b0) ** 2).sum(1).mean()))


def test_elastic_cube_recovers_its_shape_after_a_drop(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    cfg = SolverConfig(grid=GridConfig(res=(24, 24, 24), dx=0.01), dt=2e-4,
                       materials={"jelly": FixedCorotated(density=1000.0, E=3e4, nu=0.3)},
                       effects={"gravity": Gravity(), "damping": Damping(rate=3.0),
                                "floor": Boundary(faces=["z-"], mode="friction", friction=0.5),
                                "walls": Boundary(faces=["x-", "x+", "y-", "y+", "z+"], mode="slip")})
    side = 0.04
    st = block_state([[{"center": (0.115, 0.115, 0.10), "size": (side,) * 3, "material": "jelly"}]], cfg,
                     n_particles=512)
    s = Solver(cfg, 1, 512)
    s.set_state(st)
    act = st.active[0]
    squash = 0.0
    for _ in range(60):  # 1.2 s: fall (50 mm, ~1 m/s impact), bounce, come to rest
        s.step(100)
        x = s.get_state().x[0, act]
        squash = max(squash, _procrustes_rms(x, st.x[0, act]) / side)
    out = s.get_state()
    assert squash > 0.02, "the impact should deform the cube visibly"
    assert np.abs(out.v[0, act]).max() < 0.01, "at rest"
    assert out.x[0, act, 2].min() < 0.04  # on the floor (at 0.03 m)
    # shape recovered: only the static sag under its own weight remains (rho g h / E = 1.3 % strain)
    assert _procrustes_rms(out.x[0, act], st.x[0, act]) / side < 0.01
    J = np.linalg.det(out.F[0, act])
    # the mean volume is kept; per particle, J at rest scatters in a fixed lattice pattern (+-4.5%,
    # 95th percentile 0.058 measured, identical at 8378ab4~1, 5da9415 and after the particle-loop
    # bound): MLS-MPM with 8 particles per cell and no F-bar leaves such particle-level modes
    assert abs(J.mean() - 1.0) < 0.01 and np.percentile(np.abs(J - 1.0), 95) < 0.07


def test_plasticine_pressed_by_a_plate_stays_deformed_and_keeps_its_volume(ti_backend):
    _colliders()
    from crosshand.sim.scene import load_scene_config, run_scene

    cfg = load_scene_config(REPO_ROOT / "configs/sim/plasticine_press.yaml",
                            ["output.render=false", "output.ply=false", "output.states=false"])
    states = []
    summary = run_scene(cfg, None, progress=False, on_frame=lambda f, st: states.append(st))
    last = summary["final_state"]
    from crosshand.sim.scene import build_state

    st0 = build_state(cfg)
    act = st0.active[0]
    h0 = np.ptp(st0.x[0, act, 2])
    heights = [np.ptp(s.x[0, act, 2]) for s in states]
    h_min, h_end = min(heights), np.ptp(last.x[0, act, 2])
    assert h_min < 0.75 * h0                     # the plate pressed it
    assert h_end < 0.85 * h0 and h_end < h_min + 0.25 * (h0 - h_min)  # and it stayed squashed
    assert np.abs(last.v[0, act]).max() < 0.05
    # volume: sum of V0 det(F) (the plastic flow is isochoric) and the convex hull of the particles
    J = np.linalg.det(last.F[0, act])
    assert (st0.vol[0, act] * J).sum() / st0.vol[0, act].sum() == pytest.approx(1.0, abs=0.03)
    # geometric check: stack the 2D convex hulls of particle layers (each grown by half a spacing),
    # which follows the squashed shape's waist and flared base (one 3D hull would not)
    spacing = cfg.grid.dx / 2
    v0, v1 = (_layered_volume(x, spacing) for x in (st0.x[0, act], last.x[0, act]))
    assert v1 / v0 == pytest.approx(1.0, abs=0.05), (v0, v1)


def _layered_volume(x: np.ndarray, s: float) -> float:
    from scipy.spatial import ConvexHull

    r = s / 2
    z0 = x[:, 2].min() - r
    total = 0.0
    for k in range(int(np.ceil((x[:, 2].max() + r - z0) / s))):
        layer = x[(x[:, 2] >= z0 + k * s) & (x[:, 2] < z0 + (k + 1) * s)][:, :2]
        if len(layer) >= 3:
            h = ConvexHull(layer)  # 2D: .volume is the area, .area the perimeter
            total += (h.volume + h.area * r + np.pi * r * r) * s
    return total


def test_uniaxial_compression_plateaus_at_the_yield_stress(ti_backend):
    """Frictionless floor and plate, no gravity: uniaxial stress. Convention (sim/materials/von_mises.py):
    sigma_y is the uniaxial yield stress, ||dev tau|| <= sqrt(2/3) sigma_y, so the true axial stress
    F / A plateaus at sigma_y (A = A0 h0 / h, the plastic flow being isochoric)."""
    Colliders = _colliders()
    from crosshand.sim.effects.colliders import ShapeSpec
    from crosshand.sim.mpm.solver import Solver

    sigma_y, dx, side = 5e3, 0.005, 0.04
    floor = 3 * dx
    cfg = SolverConfig(grid=GridConfig(res=(32, 32, 32), dx=dx), dt=1.5e-4,
                       materials={"plasticine": VonMises(E=2e5, nu=0.3, yield_stress=sigma_y)},
                       effects={"floor": Boundary(faces=["z-"], mode="slip"),
                                "plate": Colliders(shapes=[ShapeSpec(kind="box", name="plate",
                                                                     half_extents=(0.04, 0.04, 0.005),
                                                                     position=(0.08, 0.08, floor + side + 0.0055),
                                                                     mu=0.0)])})
    st = block_state([[{"center": (0.08, 0.08, floor + side / 2), "size": (side,) * 3, "material": "plasticine"}]],
                     cfg, n_particles=4096)
    s = Solver(cfg, 1, 4096)
    s.set_state(st)
    plate = s.effects["plate"]
    act = st.active[0]
    speed = 0.04  # m/s: strain rate 1/s, the elastic wave crosses the block in 3 ms
    plate.set_velocity((0.0, 0.0, -speed))
    strains, stresses = [], []
    h0 = np.ptp(st.x[0, act, 2]) + dx / 2
    A0 = side * side
    for _ in range(70):  # 70 x 25 substeps = 0.26 s: 10.5 mm of plate travel
        plate.reset_reaction()
        s.step(25)
        force, _ = plate.reaction()
        x = s.get_state().x[0, act]
        h = np.ptp(x[:, 2]) + dx / 2
        strains.append(1 - h / h0)
        stresses.append(force[0, 0, 2] / (A0 * h0 / h))
    strains, stresses = np.array(strains), np.array(stresses)
    plateau = stresses[(strains > 0.08) & (strains < 0.22)]
    assert len(plateau) > 10
    print(f"UNIAXIAL median {np.median(plateau):.1f} Pa p90 {np.percentile(plateau, 90):.1f}")
    assert np.median(plateau) == pytest.approx(sigma_y, rel=0.15), (np.median(plateau), sigma_y)
    assert np.percentile(plateau, 90) < 1.3 * sigma_y  # a plateau, not a growing stress


# Lube et al. 2005, Phys. Rev. E 72, 041301 (quasi-2D channel collapses): normalised runout
# (L_inf - L_i) / L_i = 1.2 a for a < ~2.3 and 1.9 a^(2/3) above (a = H_i / L_i).
def lube_runout(a: float) -> float:
    return 1.2 * a if a < 2.3 else 1.9 * a ** (2 / 3)


def test_sand_column_runout_follows_lube_2005(ti_backend):
    """Three aspect ratios side by side in one batched run. At this resolution (the column is 5 cells
    wide) grid friction adds to the material's: with phi = 30 deg and a floor mu = 0.5 the runouts
    come out at 0.68-0.74 of the law (the a-dependence still right); phi = 25 deg and mu = 0.4 (a
    loosely packed sand / glass beads) land within 15 %. Stated in the report as a calibration."""
    from crosshand.sim.mpm.solver import Solver

    dx, L = 0.004, 0.02
    ratios = [0.5, 1.0, 3.0]
    wall = 3 * dx
    cfg = SolverConfig(grid=GridConfig(res=(48, 9, 24), dx=dx), dt=1.2e-4,
                       materials={"sand": DruckerPrager(density=2200.0, E=3.537e5, nu=0.3, friction_angle=25.0)},
                       effects={"gravity": Gravity(),
                                "floor": Boundary(faces=["z-"], mode="friction", friction=0.4),
                                "walls": Boundary(faces=["x-", "x+", "y-", "y+", "z+"], mode="slip")})
    y_lo, y_hi = wall, (9 - 1 - 3) * dx  # the two slip walls of the quasi-2D channel
    scenes = [[{"center": (wall + L / 2, (y_lo + y_hi) / 2, wall + a * L / 2), "size": (L, y_hi - y_lo, a * L),
                "material": "sand"}] for a in ratios]
    st = block_state(scenes, cfg, n_particles=int(np.ceil(max(ratios) * L * L * (y_hi - y_lo) / (dx / 2) ** 3)) + 8,
                     jitter=0.3, seed=1)
    s = Solver(cfg, len(ratios), st.n_particles)
    s.set_state(st)
    s.step(int(0.5 / cfg.dt))
    out = s.get_state()
    runouts = []
    for b, a in enumerate(ratios):
        x = out.x[b, out.active[b], 0]
        front = x.max() + dx / 4 - wall  # the deposit's tip (outermost particle + half its size), from the back wall
        runouts.append((front - L) / L)
        assert np.abs(out.v[b, out.active[b]]).max() < 0.05, f"a = {a}: not at rest"
    print("SAND", [(a, round(r, 3), round(lube_runout(a), 3)) for a, r in zip(ratios, runouts)])
    for a, r in zip(ratios, runouts):
        assert r == pytest.approx(lube_runout(a), rel=0.30), (a, r, lube_runout(a))


def deposit_slope(x: np.ndarray, dx: float) -> float:
    """Flank slope [deg] of a quasi-2D deposit (particles [n, 3], runout along +x): the top surface
    (95th percentile of z per dx-wide column), fitted by a line between 20 and 80 % of the
    deposit's height on the side away from its highest column."""
    bins = np.arange(x[:, 0].min(), x[:, 0].max() + dx, dx)
    idx = np.digitize(x[:, 0], bins)
    cols = [(x[idx == k, 0].mean(), np.percentile(x[idx == k, 2], 95)) for k in np.unique(idx) if (idx == k).sum() >= 3]
    xs, hs = np.array(cols).T
    floor = x[:, 2].min()
    height = hs.max() - floor
    band = (hs - floor > 0.2 * height) & (hs - floor < 0.8 * height) & (xs > xs[np.argmax(hs)])
    return float(np.degrees(np.arctan(-np.polyfit(xs[band], hs[band], 1)[0])))


def plane_strain_repose(phi_deg: np.ndarray) -> np.ndarray:
    """The stopping angle [deg] of this Drucker-Prager model in the quasi-2D (plane-strain) channel:
    in steady plastic flow the zero-dilatancy flow rule leaves no out-of-plane deviatoric stress
    (sigma_yy = p), so at the cone q/p = M = 6 sin phi / (3 - sin phi) the Mohr circle has
    R / p = q / (sqrt(3) p) = M / sqrt(3), and a layer sheared parallel to its surface stops at
    tan theta = M / sqrt(3): 24.0, 29.6, 34.7, 39.3, 43.4, 46.9 deg for phi = 20 ... 45."""
    s = np.sin(np.radians(phi_deg))
    return np.degrees(np.arctan(6.0 * s / (3.0 - s) / np.sqrt(3.0)))


def sand_collapse_slopes(phis: np.ndarray, duration: float, overrides: tuple[str, ...] = (),
                         drag: float | None = None, label: str = "SLOPES") -> np.ndarray:
    """Deposit slopes [deg] of the configs/sim/sand_column.yaml collapse on a rough floor (mu = 2,
    so the base cannot slide), one batched scene per friction angle in `phis`, after `duration`
    seconds; `drag` [1/s] adds a Damping effect (a quasi-static collapse)."""
    from crosshand.sim.mpm.solver import Solver
    from crosshand.sim.scene import build_state, load_scene_config

    cfg = load_scene_config(REPO_ROOT / "configs" / "sim" / "sand_column.yaml",
                            [f"batch={len(phis)}", "effects.floor.friction=2.0", *overrides])
    if drag is not None:
        cfg.effects["drag"] = Damping(rate=drag)
    st = build_state(cfg)
    s = Solver(cfg, batch=len(phis), n_particles=st.n_particles)
    s.set_param("sand.friction_angle", phis)
    s.set_state(st)
    s.step(int(duration / cfg.dt))
    out = s.get_state()
    slopes = np.array([deposit_slope(out.x[b][out.active[b]], cfg.grid.dx) for b in range(len(phis))])
    print(label, dict(zip(phis.tolist(), np.round(slopes, 1).tolist())))
    return slopes


@pytest.mark.slow
def test_sand_deposit_slope_rises_with_the_friction_angle_up_to_35_deg(ti_backend):
    """Deposit slope of the configs/sim/sand_column.yaml collapse (aspect 1.4, 10 x 14 cells, rough
    floor mu = 2 so the base cannot slide) for phi = 20-45 deg in one batched run, 0.45 s.
    Measured on CPU: 14.8, 21.0, 25.2, 28.4, 28.7, 29.2 deg (floor mu 0.5: 15.6, 21.5, 25.0, 27.9,
    29.0, 29.2: not the floor).

    What holds, and is asserted: the slope rises by >= 2.5 deg per 5 deg of phi up to 35 deg, lies
    below phi (a dynamic collapse runs out past its repose angle) and within 7 deg of it up to 30 deg,
    and is no flatter at 40 and 45 than at 35. What does not hold: above ~35 deg the slope stays at
    ~29 deg. Why (measured, see DruckerPrager's docstring): the collapse's inertia takes 7-11 deg
    (with a 20/s drag the same columns stop at 25.3, 32.0, 36.9, 34.7 deg for phi = 20, 30, 40, 45),
    and the quasi-static slope at high phi is limited by the resolution and by the stress-free
    (cone-tip) particles, not by the cone: phi = 40 gives 31.0 / 36.9 / 37.5 deg with the column
    5 x 7 / 10 x 14 / 15 x 21 cells wide x high, and 40 and 45 give the same slope."""
    phis = np.array([20.0, 25.0, 30.0, 35.0, 40.0, 45.0])
    slopes = sand_collapse_slopes(phis, 0.45)
    assert np.all(np.diff(slopes[:4]) >= 2.5), slopes           # measured steps 6.2, 4.2, 3.2 deg
    assert np.all(slopes < phis), slopes
    assert np.all(phis[:3] - slopes[:3] <= 7.0), slopes          # measured 5.2, 4.0, 4.8 deg below
    assert np.all(slopes[4:] >= slopes[3] - 1.0), slopes         # measured 0.3, 0.8 deg above phi = 35


@pytest.mark.slow
def test_quasi_static_sand_collapse_stops_near_the_plane_strain_angle(ti_backend):
    """The same column (10 x 14 cells) collapsing under a 20/s drag, so that inertia does not carry
    the flow past its stopping angle, for phi = 20 and 30 deg, 0.6 s. Measured on CPU: 26.2 and 31.5
    deg against the model's plane-strain stopping angle 24.0 and 34.7 (and free-collapse slopes of
    14.8 and 25.2). Asserted: within 4 deg of the plane-strain angle (the flank is 10-14 cells long,
    and at this resolution the slope falls behind from phi ~ 30 deg on, see DruckerPrager), and
    steeper than phi at phi = 20 by > 3 deg: the reference for this model in a quasi-2D channel is
    not phi itself, and a free collapse's flatter deposit is its inertia."""
    phis = np.array([20.0, 30.0])
    slopes = sand_collapse_slopes(phis, 0.6, ("grid.res=[40, 10, 24]",), drag=20.0, label="QUASI-STATIC SLOPES")
    np.testing.assert_allclose(slopes, plane_strain_repose(phis), atol=4.0)  # measured +2.2, -3.2 deg
    assert slopes[0] > phis[0] + 3.0, slopes
