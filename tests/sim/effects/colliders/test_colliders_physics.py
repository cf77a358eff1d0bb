"""Colliders inside the MPM solver: no tunnelling, reaction balance, friction, sticky vs slip.

One batched world (9 scenes, one kernel compile) is simulated once per session, driven the way the
SAPIEN coupling will drive it (set_motion once per 10 ms physics step, 50 substeps each); the
tests read its record.

  0  plasticine block on the floor, pressed 1.5 cm by a plate at 0.2 m/s, then released
  1  plasticine block hit by a thin plate (0.3 dx thick) at 6 m/s (0.15 dx per substep), 1.5 cm deep
  2  plasticine block pressed 1.5 cm by a mesh-SDF ball at 0.25 m/s, then released
  3  elastic block resting on the floor, whose origin is off the block's axis (torque)
  4  elastic block squeezed between the floor and a plate that comes down and holds
  5-8 elastic block on a 15 degree incline, mu = 0, 0.2, 0.8, inf
"""
import numpy as np
import pytest
import trimesh

from crosshand.core.frames import axis_angle_to_quat, quat_to_matrix

DX, DT, SUB = 0.01, 2.5e-4, 40        # grid spacing, substep, substeps per physics step
T_STEP = DT * SUB
N_STEPS = 20                          # 0.2 s
G = 9.81
RES = 20
C = 0.095                             # domain centre (x, y) [m]
FLOOR_TOP = 0.05
THETA = np.deg2rad(15.0)
INCLINE_MU = [0.0, 0.2, 0.8, np.inf]
FLOOR_HALF = (0.08, 0.08, 0.02)
PRESS_HALF = (0.045, 0.045, 0.01)
THIN_HALF = (0.045, 0.045, 0.0015)
BALL_R = 0.02
DOUGH = (0.06, 0.06, 0.03)
JELLY = (0.04, 0.04, 0.04)
CUBE = 0.03
GAP = 0.006                            # initial clearance above a surface (> the dx/2 contact layer)
OFFSET3 = np.array([0.03, 0.0, 0.0])    # scene 3: floor origin offset from the block axis


def box_phi(p_local, half):
    q = np.abs(p_local) - np.asarray(half)
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


def _scene_bodies():
    from crosshand.sim.mpm.particles import ParticleSet, sample_box

    z_dough = FLOOR_TOP + GAP + DOUGH[2] / 2
    z_jelly = FLOOR_TOP + GAP + JELLY[2] / 2
    dough = ParticleSet(*sample_box((C, C, z_dough), DOUGH, DX / 2), "dough")
    jelly = ParticleSet(*sample_box((C, C, z_jelly), JELLY, DX / 2), "jelly")
    R = quat_to_matrix(axis_angle_to_quat([1, 0, 0], THETA))
    x, vol = sample_box((0, 0, 0), (CUBE,) * 3, DX / 2)
    # start up the slope, so the frictionless block stays on the plate and in the domain
    centre = np.array([C, C, 0.08]) + R @ np.array([0, 0.04, FLOOR_HALF[2] + GAP + CUBE / 2])
    cube = ParticleSet(x @ R.T + centre, vol, "jelly")
    return [[dough], [dough], [dough], [jelly], [jelly]] + [[cube]] * 4


def _press_z(t, start, depth, speed, t0=0.03, hold=0.05):
    """Height of a pressing tool's reference: down `depth` at `speed` from t0, hold, back up."""
    t_down = depth / speed
    if t < t0:
        return start
    if t < t0 + t_down:
        return start - speed * (t - t0)
    if t < t0 + t_down + hold:
        return start - depth
    return min(start, start - depth + speed * (t - t0 - t_down - hold))


@pytest.fixture(scope="session")
def world(ti_backend):
    from crosshand.sim.effects import Gravity
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec
    from crosshand.sim.materials.elastic import FixedCorotated
    from crosshand.sim.materials.von_mises import VonMises
    from crosshand.sim.mpm.config import GridConfig, SolverConfig
    from crosshand.sim.mpm.particles import assemble_state
    from crosshand.sim.mpm.solver import Solver

    ball = trimesh.creation.icosphere(subdivisions=3, radius=BALL_R)
    shapes = [ShapeSpec(kind="box", name="floor", half_extents=FLOOR_HALF, mu=0.5),
              ShapeSpec(kind="box", name="press", half_extents=PRESS_HALF, mu=0.5),
              ShapeSpec(kind="box", name="thin", half_extents=THIN_HALF, mu=0.5),
              ShapeSpec.from_arrays(ball.vertices, ball.faces, name="ball", mu=0.5)]
    cfg = SolverConfig(grid=GridConfig(res=(RES, RES, RES), dx=DX), dt=DT,
                       materials={"dough": VonMises(), "jelly": FixedCorotated(density=1000.0, E=5e4)},
                       effects={"gravity": Gravity(), "tools": Colliders(shapes=shapes)})
    bodies = _scene_bodies()
    state = assemble_state(bodies, cfg.materials)
    B = len(bodies)
    solver = Solver(cfg, batch=B, n_particles=state.n_particles)
    solver.set_state(state)
    tools = solver.effects["tools"]
    names = tools.names
    S = len(names)
    # which tools each scene uses
    use = {0: ["floor", "press"], 1: ["floor", "thin"], 2: ["floor", "ball"], 3: ["floor"], 4: ["floor", "press"],
           5: ["floor"], 6: ["floor"], 7: ["floor"], 8: ["floor"]}
    tools.set_shape_active(np.array([[n in use[b] for n in names] for b in range(B)]))
    # floor poses (scene 3 off-axis, 5-8 inclined) and incline friction
    floor_p = np.tile([C, C, FLOOR_TOP - FLOOR_HALF[2]], (B, 1))
    floor_q = np.tile([1.0, 0, 0, 0], (B, 1))
    floor_p[3] += OFFSET3
    floor_p[5:] = [C, C, 0.08]
    floor_q[5:] = axis_angle_to_quat([1, 0, 0], THETA)
    tools.set_pose(floor_p, floor_q, shapes="floor")
    tools.set_friction(np.array(INCLINE_MU), shapes="floor", scenes=[5, 6, 7, 8])
    dough_top = FLOOR_TOP + GAP + DOUGH[2]
    jelly_top = FLOOR_TOP + GAP + JELLY[2]
    press_start = np.full(B, 0.2)
    press_start[0] = dough_top + GAP + PRESS_HALF[2]
    press_start[4] = jelly_top + GAP + PRESS_HALF[2]
    thin_start = dough_top + GAP + THIN_HALF[2]
    ball_start = dough_top + GAP + BALL_R

    def targets(t):
        press = press_start.copy()
        press[0] = _press_z(t, press_start[0], 0.015 + GAP, 0.2)
        press[4] = _press_z(t, press_start[4], 0.004 + GAP, 0.1, hold=10.0)  # squeeze 4 mm and hold
        thin = _press_z(t, thin_start, 0.015 + GAP, 6.0, hold=10.0)
        ball = _press_z(t, ball_start, 0.015 + GAP, 0.25)
        return press, thin, ball

    def place(t, motion):
        press, thin, ball = targets(t)
        for name, z in (("press", press), ("thin", np.full(B, thin)), ("ball", np.full(B, ball))):
            p = np.stack([np.full(B, C), np.full(B, C), z], 1)
            if motion:
                tools.set_motion(p, (1.0, 0, 0, 0), T_STEP, shapes=name)
            else:
                tools.set_pose(p, (1.0, 0, 0, 0), shapes=name)

    place(0.0, motion=False)
    mass = solver.particle_mass()
    M = mass.sum(1)
    rec = {"depth": np.zeros((N_STEPS, B, S)), "P": [], "J": [], "L": [], "com": [], "vcom": [], "t": [],
           "M": M, "names": names, "bake": tools.bakes[0]}

    def momentum(st):
        return np.einsum("bn,bnk->bk", mass, st.v.astype(np.float64))

    st = solver.get_state()
    rec["P"].append(momentum(st))
    rec["com"].append(np.einsum("bn,bnk->bk", mass, st.x) / M[:, None])
    rec["vcom"].append(rec["P"][-1] / M[:, None])
    for k in range(N_STEPS):
        t_end = (k + 1) * T_STEP
        place(t_end, motion=True)
        tools.reset_reaction()
        solver.step(SUB)
        J, L = tools.reaction_impulse()
        st = solver.get_state()
        rec["J"].append(J)
        rec["L"].append(L)
        rec["P"].append(momentum(st))
        rec["com"].append(np.einsum("bn,bnk->bk", mass, st.x) / M[:, None])
        rec["vcom"].append(rec["P"][-1] / M[:, None])
        rec["t"].append(t_end)
        pos, quat = tools.pose()
        active = tools.table.active
        for b in range(B):
            x = st.x[b][st.active[b]].astype(np.float64)
            for s, name in enumerate(names):
                if not active[b, s]:
                    continue
                local = (x - pos[b, s]) @ quat_to_matrix(quat[b, s])
                if name == "ball":
                    bk = rec["bake"]
                    inbox = np.all((local > bk.origin) & (local < bk.upper), axis=1)
                    phi = np.full(len(local), np.inf)
                    phi[inbox] = bk.sample(local[inbox])
                else:
                    phi = box_phi(local, {"floor": FLOOR_HALF, "press": PRESS_HALF, "thin": THIN_HALF}[name])
                rec["depth"][k, b, s] = max(0.0, -phi.min())
    for key in ("P", "J", "L", "com", "vcom"):
        rec[key] = np.array(rec[key])
    rec["final"] = st
    rec["tools"] = tools
    return rec


def test_no_particle_deeper_than_half_a_cell_inside_any_collider(world):
    depth = world["depth"]
    worst = depth.max(axis=0)  # [B, S]
    print("worst depth / dx per scene and tool", world["names"], np.round(worst / DX, 3).tolist())
    for b in range(depth.shape[1]):
        for s, name in enumerate(world["names"]):
            assert worst[b, s] < 0.5 * DX, f"scene {b}: a particle ended {worst[b, s] / DX:.2f} dx inside {name!r}"
    # the presses really pressed: the tools went well below the undeformed top of the dough
    assert world["com"][-1][1, 2] < world["com"][0][1, 2]


def test_tools_deform_the_plasticine_and_it_stays_deformed(world):
    st = world["final"]
    for b in (0, 1):
        z = st.x[b][st.active[b]][:, 2]
        height = np.quantile(z, 0.99) - np.quantile(z, 0.01)
        assert height < DOUGH[2] - 0.01, f"scene {b}: block height {height:.4f} m (not pressed)"


def test_momentum_balance_closes_exactly_in_every_scene(world):
    """P(t1) - P(t0) = -M g T z - sum_s J_s over each physics step: every impulse the colliders
    took from the material is in the reaction (grid and particle stages)."""
    P, J, M = world["P"], world["J"], world["M"]
    dP = P[1:] - P[:-1]                                  # [K, B, 3]
    gravity = np.zeros(3)
    gravity[2] = -G * T_STEP
    predicted = M[None, :, None] * gravity - J.sum(axis=2)
    scale = (M * G * T_STEP).max()
    np.testing.assert_allclose(dP, predicted, atol=2e-3 * scale)
    assert np.abs(J).max() > 0.5 * scale  # contact impulses are not trivially small


def test_resting_block_reaction_is_its_weight_and_torque_about_the_origin(world):
    names, M = world["names"], world["M"]
    floor = names.index("floor")
    window = slice(8, None)                               # after landing: t in [0.08, 0.2] s
    T = T_STEP * len(world["t"][window])
    F = world["J"][window, 3, floor].sum(0) / T
    tau = world["L"][window, 3, floor].sum(0) / T
    W = M[3] * G
    np.testing.assert_allclose(F, [0.0, 0.0, -W], atol=0.03 * W)
    # the load acts through the block's axis, a distance OFFSET3 from the floor's origin:
    # tau = (c - o) x F with c - o = -OFFSET3 (+ a vertical part that F has no lever for)
    np.testing.assert_allclose(tau, np.cross(-OFFSET3, [0.0, 0.0, -W]), atol=0.05 * W * np.linalg.norm(OFFSET3))


def test_squeezed_block_floor_carries_weight_plus_plate_load(world):
    names, M = world["names"], world["M"]
    window = slice(12, None)
    T = T_STEP * len(world["t"][window])
    Ff = world["J"][window, 4, names.index("floor")].sum(0) / T
    Fp = world["J"][window, 4, names.index("press")].sum(0) / T
    W = M[4] * G
    assert Fp[2] > 0.3 * W  # the block pushes the plate up: it is squeezed
    np.testing.assert_allclose(Ff[2], -(W + Fp[2]), atol=0.03 * W + 0.03 * Fp[2])


def _slope_acceleration(world, b):
    down = -np.array([0.0, np.cos(THETA), np.sin(THETA)])
    v = world["vcom"][:, b] @ down
    t = np.concatenate([[0.0], world["t"]])
    sel = t >= 0.08
    return np.polyfit(t[sel], v[sel], 1)[0], world["com"][:, b] @ down, t


@pytest.mark.parametrize("i, mu", list(enumerate(INCLINE_MU)))
def test_incline_coulomb_friction_sticky_and_slip(world, i, mu):
    a, s, t = _slope_acceleration(world, 5 + i)
    expected = max(G * (np.sin(THETA) - mu * np.cos(THETA)), 0.0) if np.isfinite(mu) else 0.0
    if expected > 0:  # slides with g (sin - mu cos)
        print(f"mu={mu}: a = {a:.4f} m/s^2, expected {expected:.4f}")
        assert a == pytest.approx(expected, rel=0.2), f"mu={mu}: a={a:.3f}, expected {expected:.3f} m/s^2"
    else:  # static friction (mu > tan 15 deg) and sticky hold the block
        late = t >= 0.08
        moved = s[late].max() - s[late].min()
        v_end = world["vcom"][-1, 5 + i] @ -np.array([0.0, np.cos(THETA), np.sin(THETA)])
        print(f"mu={mu}: a = {a:.4f} m/s^2, moved {moved * 1000:.3f} mm, v_end {v_end * 1000:.2f} mm/s")
        # (the frictionless block moves 35 mm in this window; what remains here is elastic ringing
        # of the soft block after it landed)
        assert moved < 2e-3 and abs(v_end) < 0.01 and abs(a) < 0.1 * G * np.sin(THETA), \
            f"mu={mu}: the block crept {moved * 1000:.2f} mm down the slope (a = {a:.3f} m/s^2)"
