"""Node-level contact of the colliders effect: projection, Coulomb friction, sticky/slip, rigid
velocity of moving shapes, reaction impulse and torque, per-scene flags, kernel-side pose
interpolation. Tiny kernels that call the effect's hooks directly (no solver)."""
import numpy as np
import pytest
import trimesh

from crosshand.core.errors import ConfigError
from crosshand.core.frames import axis_angle_to_quat, quat_to_matrix
from support.tolerance import rounding_atol

DX = 0.01
DT = 1e-4
HALF = (0.05, 0.04, 0.02)


def ref_project(v, vc, n, mu):
    """Independent numpy statement of the contact rule (README: Contact)."""
    if np.isinf(mu):
        return vc.copy()
    vr = v - vc
    vn = vr @ n
    if vn >= 0:
        return v.copy()
    vt = vr - vn * n
    t = np.linalg.norm(vt)
    vt = np.zeros(3) if t <= -mu * vn else vt * (1 + mu * vn / t)
    return vc + vt


@pytest.fixture(scope="module")
def rig(ti_backend, tmp_path_factory):
    import taichi as ti

    from crosshand.sim.effects.colliders import Colliders, ShapeSpec
    from crosshand.sim.params import ModelInfo

    m = trimesh.creation.box(extents=2 * np.array(HALF))
    col = Colliders(shapes=[
        ShapeSpec(kind="box", name="slab", half_extents=HALF, mu=0.5),
        ShapeSpec.from_arrays(m.vertices, m.faces, name="slab_mesh", mu=0.5, spacing=0.0025),
        ShapeSpec(kind="sphere", name="ball", radius=0.03, mu=0.5),
    ])
    info = ModelInfo(batch=2, dx=DX, lo=(0.0, 0.0, 0.0), res=(8, 8, 8), padding=1, dt=DT)
    col.build("col", info)
    n_max = 64
    xs = ti.Vector.field(3, ti.f32, shape=n_max)
    vs = ti.Vector.field(3, ti.f32, shape=n_max)
    ms = ti.field(ti.f32, shape=n_max)
    bs = ti.field(ti.i32, shape=n_max)
    out = ti.Vector.field(3, ti.f32, shape=n_max)
    pose_p = ti.Vector.field(3, ti.f32, shape=(2, 3))
    pose_R = ti.Matrix.field(3, 3, ti.f32, shape=(2, 3))

    @ti.kernel
    def grid(n: ti.i32, alpha: ti.f32):
        for i in range(n):
            out[i] = col.apply_grid(bs[i], ti.Vector([0, 0, 0]), xs[i], vs[i], ms[i], DT, 0.0, alpha)

    @ti.kernel
    def particles(n: ti.i32, alpha: ti.f32):
        for i in range(n):
            x, v = col.apply_particle(bs[i], i, xs[i], vs[i], ms[i], DT, 0.0, alpha)
            xs[i] = x
            out[i] = v

    @ti.kernel
    def poses(alpha: ti.f32):
        for b, s in pose_p:
            pose_p[b, s] = col._position(b, s, alpha)
            R, v, w = col._frame(b, s, alpha)
            pose_R[b, s] = R

    def run(x, v, m, b, alpha=1.0, kernel="grid"):
        n = len(x)
        pad = lambda a, k: np.concatenate([np.asarray(a, np.float32).reshape(n, *k), np.zeros((n_max - n, *k), np.float32)])
        xs.from_numpy(pad(x, (3,)))
        vs.from_numpy(pad(v, (3,)))
        ms.from_numpy(pad(m, ()))
        bs.from_numpy(np.concatenate([np.asarray(b, np.int32), np.zeros(n_max - n, np.int32)]))
        col.begin_step(1, DT)
        (grid if kernel == "grid" else particles)(n, alpha)
        col.end_step()
        return out.to_numpy()[:n].astype(np.float64), xs.to_numpy()[:n].astype(np.float64)

    def pose_at(alpha, n_substeps=1):
        col.begin_step(n_substeps, DT)
        poses(alpha)
        return pose_p.to_numpy(), pose_R.to_numpy()

    def only(name):
        mask = np.array([s == name for s in col.names])
        col.set_shape_active(mask[None, :].repeat(2, 0))

    return col, run, pose_at, only


def _reset(col, only, name):
    col.set_pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    col.set_velocity((0.0, 0.0, 0.0))
    col.set_friction(0.5)
    only(name)
    col.reset_reaction()


@pytest.mark.parametrize("shape", ["slab", "slab_mesh"])
def test_static_slab_projection_friction_and_skin(rig, shape):
    col, run, _, only = rig
    _reset(col, only, shape)
    top = HALF[2]
    x = np.array([[0.0, 0.0, top - 0.004],     # inside, approaching, slides (|vt| > mu |vn|)
                  [0.01, 0.0, top - 0.004],    # inside, approaching, static friction holds
                  [0.0, 0.01, top - 0.004],    # inside, separating: untouched
                  [0.0, 0.0, top + 0.3 * DX],  # in the skin (dx / 2): projected
                  [0.0, 0.0, top + 0.7 * DX],  # beyond the skin: untouched
                  [0.2, 0.2, 0.2]])            # far away
    v = np.array([[3.0, 0.0, -2.0], [0.5, 0.5, -2.0], [1.0, 0.0, 2.0], [0.0, 1.5, -1.0],
                  [0.0, 0.0, -1.0], [0.0, 0.0, -5.0]])
    m = np.array([1.0, 2.0, 1.0, 0.5, 1.0, 1.0])
    got, _ = run(x, v, m, [0] * 6)
    n = np.array([0.0, 0.0, 1.0])
    want = np.array([ref_project(v[i], np.zeros(3), n, 0.5) for i in range(4)] + [v[4], v[5]])
    np.testing.assert_allclose(got, want, atol=2e-5 if shape == "slab" else 1e-4)
    np.testing.assert_allclose(want[0], [2.0, 0.0, 0.0])
    np.testing.assert_allclose(want[1], [0.0, 0.0, 0.0])
    # reaction: the momentum the nodes lost, and its moment about the shape's origin (0, 0, 0)
    J, L = col.reaction_impulse()
    dp = m[:, None] * (v - got)
    np.testing.assert_allclose(J[0, col.names.index(shape)], dp.sum(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(L[0, col.names.index(shape)], np.cross(x, dp).sum(0), rtol=1e-4, atol=1e-6)
    assert np.all(J[1] == 0)  # scene 1 saw no node


@pytest.mark.parametrize("mu", [0.0, np.inf])
def test_slip_and_sticky(rig, mu):
    col, run, _, only = rig
    _reset(col, only, "slab")
    col.set_friction(mu)
    x = np.array([[0.0, 0.0, HALF[2] - 0.004]] * 2)
    v = np.array([[3.0, 0.0, -2.0], [1.0, 0.0, 2.0]])  # approaching, separating
    got, _ = run(x, v, [1.0, 1.0], [0, 0])
    if mu == 0.0:  # slip: only the approaching normal part goes
        np.testing.assert_allclose(got, [[3.0, 0.0, 0.0], [1.0, 0.0, 2.0]], atol=1e-6)
    else:  # sticky: the material moves with the collider (here at rest), separation included
        np.testing.assert_allclose(got, 0.0, atol=1e-7)


def test_moving_rotating_shape_uses_its_rigid_velocity(rig):
    col, run, _, only = rig
    _reset(col, only, "ball")
    c = np.array([0.1, 0.1, 0.1])
    vlin, w = np.array([0.2, -0.1, 0.3]), np.array([0.0, 0.0, 20.0])
    col.set_pose(c, (1.0, 0.0, 0.0, 0.0), scenes=1)
    col.set_velocity(vlin, w, scenes=1)
    col.set_friction(0.3)
    # at alpha = 1 of a one-substep step the ball's centre has moved by vlin * dt
    p = c + vlin * DT
    dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0.0, 0.8], [0, -0.6, -0.8]])
    x = p + 0.028 * dirs  # just inside the 0.03 m ball
    v = np.array([[-1.0, 0.5, 0.0], [0.3, -2.0, 0.1], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    got, _ = run(x, v, [1.0] * 4, [1] * 4)
    R = x - p
    want = np.array([ref_project(v[i], vlin + np.cross(w, R[i]), dirs[i], 0.3) for i in range(4)])
    np.testing.assert_allclose(got, want, atol=3e-5)
    J, L = col.reaction_impulse()
    dp = v - got
    np.testing.assert_allclose(J[1, 2], dp.sum(0), atol=1e-5)
    np.testing.assert_allclose(L[1, 2], np.cross(R, dp).sum(0), atol=1e-6)
    # the pose integrated the twist over the step (host side, exact for a constant twist)
    pos, quat = col.pose()
    np.testing.assert_allclose(pos[1, 2], p, atol=1e-12)
    np.testing.assert_allclose(quat[1, 2], axis_angle_to_quat([0, 0, 1], 20.0 * DT), atol=1e-12)


def test_inactive_shape_and_scene_cost_nothing(rig):
    col, run, _, only = rig
    _reset(col, only, "slab")
    col.set_shape_active(False, shapes="slab", scenes=1)
    x = np.array([[0.0, 0.0, 0.0]] * 2)
    v = np.array([[0.0, 0.0, -1.0]] * 2)
    got, _ = run(x, v, [1.0, 1.0], [0, 1])
    np.testing.assert_allclose(got[0], 0.0, atol=1e-7)  # scene 0: stopped (inside, mu = 0.5)
    np.testing.assert_allclose(got[1], v[1])           # scene 1: shape off


def test_particle_guard_puts_particles_on_the_surface(rig):
    col, run, _, only = rig
    _reset(col, only, "slab")
    col.set_velocity((0.0, 0.0, 0.5))  # the slab rises
    x = np.array([[0.01, 0.0, HALF[2] - 0.006], [0.0, 0.0, HALF[2] + 0.002]])
    v = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    got_v, got_x = run(x, v, [1.0, 1.0], [0, 0], kernel="particles")
    top = HALF[2] + 0.5 * DT  # surface at alpha = 1
    np.testing.assert_allclose(got_x[0], [0.01, 0.0, top], atol=1e-6)
    np.testing.assert_allclose(got_v[0], [0.0, 0.0, 0.5], atol=1e-6)  # moves with the slab
    np.testing.assert_allclose(got_x[1], x[1], atol=1e-7)           # outside: untouched
    J, _ = col.reaction_impulse()
    np.testing.assert_allclose(J[0, 0], [0.0, 0.0, -1.5], atol=1e-5)  # m (v_old - v_new)


def test_set_motion_interpolates_in_the_kernel_and_ends_exactly(rig):
    col, run, pose_at, only = rig
    _reset(col, only, "slab")
    p0, p1 = np.array([0.1, 0.2, 0.3]), np.array([0.13, 0.17, 0.36])
    q0 = axis_angle_to_quat([0, 0, 1], 0.3)
    q1 = axis_angle_to_quat([1, 1, 0], 1.1)
    T, n = 0.2, 2000  # one physics step of 2000 substeps
    col.set_motion(p1, q1, duration=T, start_position=p0, start_quaternion=q0)
    pos, R = pose_at(1.0, n)
    # the end pose: the kernel evaluates p0 + alpha (p1 - p0) in float32 at alpha = 1, exact on
    # this CPU but free to fuse or reorder elsewhere (CUDA's FMA): 3 roundings of values <= |p|
    end_atol = rounding_atol(np.float32, float(np.abs(np.r_[p0, p1]).max()), 3)
    np.testing.assert_allclose(pos[0, 0], p1.astype(np.float32), rtol=0, atol=end_atol)
    np.testing.assert_allclose(R[0, 0], quat_to_matrix(q1), atol=2e-7)
    pos, R = pose_at(0.5, n)
    np.testing.assert_allclose(pos[0, 0], 0.5 * (p0 + p1), atol=1e-7)
    from crosshand.core.frames import quat_slerp
    np.testing.assert_allclose(R[0, 0], quat_to_matrix(quat_slerp(q0, q1, 0.5)), atol=1e-6)
    # velocities consistent with the motion: (p1 - p0) / T and the slerp's constant angular velocity
    v, w = col.velocity()
    np.testing.assert_allclose(v[0, 0], (p1 - p0) / T)
    R_rel = quat_to_matrix(q1) @ quat_to_matrix(q0).T
    angle = np.arccos((np.trace(R_rel) - 1) / 2)
    np.testing.assert_allclose(np.linalg.norm(w[0, 0]) * T, angle, rtol=1e-9)
    # a window of 6 steps whose lengths sum to slightly less than the duration in floating point
    # (6 x 0.0333 s): the kernel reaches the end pose exactly at the last substep, and the host
    # pose after the 6th step is exactly the end pose
    col.set_motion(p0, q0, duration=6 * (333 * DT), start_position=p1, start_quaternion=q1)
    for _ in range(5):
        col.begin_step(333, DT)
        col.end_step()
    pos, R = pose_at(1.0, 333)
    np.testing.assert_allclose(pos[0, 0], p0.astype(np.float32), rtol=0, atol=end_atol)
    col.end_step()
    pos, quat = col.pose()
    # the host snaps to the end pose when the window is used up (a rule, not arithmetic): exact
    assert np.array_equal(pos[0, 0], p0) and np.array_equal(quat[0, 0], q0 / np.linalg.norm(q0))
    pos, R = pose_at(1.0, n // 4)
    np.testing.assert_allclose(pos[0, 0], p0.astype(np.float32), rtol=0, atol=end_atol)
    v, w = col.velocity()
    assert np.all(v[0, 0] == 0) and np.all(w[0, 0] == 0)


def test_bad_run_time_input_gives_clear_errors(rig):
    col, *_ = rig
    with pytest.raises(ConfigError, match="NaN or inf.*scene 1.*'ball'"):
        col.set_pose([[[0, 0, 0]] * 3, [[0, 0, 0]] * 2 + [[np.nan, 0, 0]]], (1, 0, 0, 0))
    with pytest.raises(ConfigError, match="zero norm"):
        col.set_pose((0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ConfigError, match="duration must be > 0"):
        col.set_motion((0, 0, 0), (1, 0, 0, 0), duration=0.0)
    with pytest.raises(ConfigError, match="unknown shape 'nope'; shapes: slab, slab_mesh, ball"):
        col.set_velocity((0, 0, 0), shapes="nope")
    with pytest.raises(ConfigError, match="mu must be >= 0"):
        col.set_friction(-0.1)
    with pytest.raises(ConfigError, match=r"expected shape \(2, 3, 3\)"):
        col.set_pose(np.zeros((5, 3)), (1, 0, 0, 0))


def test_friction_scale_is_a_per_scene_parameter_of_every_shape(ti_backend):
    """`<colliders>.friction_scale` multiplies each shape's mu per scene at run time (what diagnosis
    fits for hand-object friction); sticky shapes stay sticky, even at scale 0."""
    from crosshand.sim.effects.colliders import Colliders
    from crosshand.sim.effects.colliders import motion as M
    from crosshand.sim.mpm import GridConfig, SolverConfig
    from crosshand.sim.mpm.solver import Solver
    from crosshand.sim.materials import VonMises

    shapes = [{"kind": "box", "name": "a", "half_extents": [0.02, 0.02, 0.01], "mu": 0.4},
              {"kind": "sphere", "name": "b", "radius": 0.01, "mu": float("inf")}]
    cfg = SolverConfig(grid=GridConfig(res=(16, 16, 16), dx=0.01), dt=1e-4,
                       materials={"clay": VonMises()}, effects={"tool": Colliders(shapes=shapes)})
    s = Solver(cfg, batch=3, n_particles=8)
    assert "tool.friction_scale" in s.param_names()
    s.set_param("tool.friction_scale", [1.0, 0.5, 0.0])
    # what solver.step does first: the effect packs its run-time table for the kernels (calling it
    # alone, as the rig above does, keeps this solver's substep from compiling for one check)
    s.effects["tool"].begin_step(1, s.dt)
    mu = s.effects["tool"].motion.to_numpy()[..., M.MU]
    np.testing.assert_allclose(mu[:, 0], [0.4, 0.2, 0.0], rtol=1e-6)
    assert np.all(mu[:, 1] > 1e30)
    with pytest.raises(ConfigError, match="friction_scale"):
        s.set_param("tool.friction_scale", -1.0)
