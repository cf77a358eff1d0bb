"""The MLS-MPM stages as @ti.func bodies (Hu et al. 2018, "A moving least squares material point
method", quadratic B-splines, APIC affine transfer). Each stage reads its inputs as (template)
arguments and writes only its outputs; `build_substep` inlines them, in the order of the recipe,
into ONE kernel per substep (each stage stays a parallel top-level loop of that kernel), so a
substep costs one launch.

Layout (B scenes, N padded particles per scene, grid res = (R0, R1, R2)):
    particles P.x, P.v [B, N] 3-vectors; P.C, P.F [B, N] 3x3; P.Jp, P.vol [B, N] f32;
              P.mat, P.active [B, N] i32;
              P.hi [] i32: 1 + the highest active particle index over the scenes (particle loops
              run over [0, hi) only, see particle_at)
    grid      G.v [B, R0, R1, R2] 3-vectors (momentum after P2G, velocity after the grid stage),
              G.m [B, R0, R1, R2] f32. G.tb > 0: G.touched [B, ceil(R / tb)...] i32 stamps of the
              tb^3-node blocks P2G wrote in, G.stamp [] i32 the current stamp (see _advance_stamp).
`geo` carries compile-time constants: dx, inv_dx, lo (3 floats), res (3 ints).
"""

import taichi as ti


@ti.func
def stencil(xp, geo: ti.template()):
    """Base node and quadratic B-spline weights of a particle at xp. The base index is clamped so
    no kernel reads outside the grid even for a particle that left the domain (the check reports it)."""
    lo = ti.Vector(geo.lo)
    fx = (xp - lo) * geo.inv_dx
    base = ti.cast(ti.floor(fx - 0.5), ti.i32)
    for d in ti.static(range(3)):
        base[d] = ti.min(ti.max(base[d], 0), geo.res[d] - 3)
    fr = fx - ti.cast(base, ti.f32)  # in [0.5, 1.5) for a particle inside the domain
    w = [0.5 * (1.5 - fr) ** 2, 0.75 - (fr - 1.0) ** 2, 0.5 * (fr - 0.5) ** 2]
    return base, fr, w


@ti.func
def particle_at(P: ti.template(), i):
    """Scene and particle of flat index i of a particle loop `for i in range(P.B * P.hi[None])`.
    Why not `for b, p in P.x`: a struct-for covers all N padded slots, and Taichi's CPU backend
    splits it into contiguous chunks, so when the active particles are a prefix (an env padded
    for its largest object) one thread gets them all (docs/benchmarks.md, "particle loops")."""
    return i // P.hi[None], i % P.hi[None]


@ti.func
def _block_live(G: ti.template(), b, i, j, k, stamp):
    """Touched-block skipping (G.tb > 0). Invariant: a grid node is non-zero only inside a block
    whose stamp is the current one (every P2G write stamps its block). Each clear first advances
    the stamp, zeroes the blocks stamped with the previous value and leaves every other block (all
    zero already) alone; the grid stage visits only blocks stamped now. So the full-grid passes
    read one cached i32 per block instead of every node's 16 bytes where most blocks are empty."""
    live = True
    if ti.static(G.tb > 0):
        live = G.touched[b, i // G.tb, j // G.tb, k // G.tb] == stamp
    return live


@ti.func
def _stamp(G: ti.template()):
    s = 0
    if ti.static(G.tb > 0):
        s = G.stamp[None]
    return s


@ti.func
def _advance_stamp(G: ti.template()):
    if ti.static(G.tb > 0):
        G.stamp[None] += 1  # a serial statement of the kernel, before the clear loop


@ti.func
def clear_grid(G: ti.template()):
    _advance_stamp(G)
    for b, i, j, k in G.m:
        if _block_live(G, b, i, j, k, _stamp(G) - 1):
            G.v[b, i, j, k] = ti.Vector([0.0, 0.0, 0.0])
            G.m[b, i, j, k] = 0.0


@ti.func
def p2g(P: ti.template(), G: ti.template(), materials: ti.template(), geo: ti.template(), dt):
    """Particle to grid: F_trial = (I + dt C) F, material update (return mapping + Kirchhoff stress
    tau), then scatter mass and MLS momentum m v + (m C - dt V0 4/dx^2 tau) (x_i - x_p)."""
    for i in range(P.B * P.hi[None]):
        b, p = particle_at(P, i)
        if P.active[b, p] != 0:
            xp = P.x[b, p]
            base, fr, w = stencil(xp, geo)
            Cp = P.C[b, p]
            F_trial = (ti.Matrix.identity(ti.f32, 3) + dt * Cp) @ P.F[b, p]
            Jp = P.Jp[b, p]
            F_new = F_trial
            Jp_new = Jp
            tau = ti.Matrix.zero(ti.f32, 3, 3)
            rho = 0.0
            mid = P.mat[b, p]
            if ti.static(len(materials) == 1):  # a single material needs no dispatch branch
                F_new, Jp_new, tau = materials[0].update_particle(F_trial, Cp, Jp, b, p)
                rho = materials[0].prm.density[b]
            else:
                for k in ti.static(range(len(materials))):
                    if mid == k:
                        F_new, Jp_new, tau = materials[k].update_particle(F_trial, Cp, Jp, b, p)
                        rho = materials[k].prm.density[b]
            P.F[b, p] = F_new
            P.Jp[b, p] = Jp_new
            vol = P.vol[b, p]
            mass = rho * vol
            affine = (-dt * vol * 4.0 * geo.inv_dx * geo.inv_dx) * tau + mass * Cp
            mv = mass * P.v[b, p]
            if ti.static(G.tb > 0):  # stamp the (up to 2 x 2 x 2) blocks the stencil spans
                stamp = _stamp(G)
                for ci, cj, ck in ti.static(ti.ndrange(2, 2, 2)):
                    G.touched[b, (base[0] + 2 * ci) // G.tb, (base[1] + 2 * cj) // G.tb,
                              (base[2] + 2 * ck) // G.tb] = stamp
            for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                offset = ti.Vector([i, j, k])
                dpos = (ti.cast(offset, ti.f32) - fr) * geo.dx
                weight = w[i][0] * w[j][1] * w[k][2]
                node = base + offset
                G.v[b, node[0], node[1], node[2]] += weight * (mv + affine @ dpos)
                G.m[b, node[0], node[1], node[2]] += weight * mass


@ti.func
def grid_update(G: ti.template(), effects: ti.template(), geo: ti.template(), dt, t, alpha):
    """Momentum -> velocity, then the grid-stage effects in order (forces, then walls/colliders).
    An effect whose per-scene flag is off costs one branch."""
    for b, i, j, k in G.m:
        m = 0.0
        if _block_live(G, b, i, j, k, _stamp(G)):
            m = G.m[b, i, j, k]
        if m > 0.0:
            v = G.v[b, i, j, k] / m
            I = ti.Vector([i, j, k])
            x = ti.Vector(geo.lo) + ti.cast(I, ti.f32) * geo.dx
            for e in ti.static(effects):
                if e.active_flag[b] != 0:
                    v = e.apply_grid(b, I, x, v, m, dt, t, alpha)
            G.v[b, i, j, k] = v


@ti.func
def particle_mass(P: ti.template(), materials: ti.template(), b, p):
    """m_p = rho(material, scene) V0 [kg]."""
    rho = 0.0
    if ti.static(len(materials) == 1):
        rho = materials[0].prm.density[b]
    else:
        mid = P.mat[b, p]
        for k in ti.static(range(len(materials))):
            if mid == k:
                rho = materials[k].prm.density[b]
    return rho * P.vol[b, p]


@ti.func
def g2p(P: ti.template(), G: ti.template(), materials: ti.template(), effects: ti.template(),
        geo: ti.template(), dt, t, alpha):
    """Grid to particle: v = sum w v_i, C = 4/dx^2 sum w v_i (x_i - x_p)^T, x += dt v, then the
    particle-stage effects."""
    for i in range(P.B * P.hi[None]):
        b, p = particle_at(P, i)
        if P.active[b, p] != 0:
            xp = P.x[b, p]
            base, fr, w = stencil(xp, geo)
            new_v = ti.Vector([0.0, 0.0, 0.0])
            new_C = ti.Matrix.zero(ti.f32, 3, 3)
            for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                offset = ti.Vector([i, j, k])
                dpos = ti.cast(offset, ti.f32) - fr
                weight = w[i][0] * w[j][1] * w[k][2]
                g_v = G.v[b, base[0] + i, base[1] + j, base[2] + k]
                new_v += weight * g_v
                new_C += (4.0 * geo.inv_dx * weight) * g_v.outer_product(dpos)
            new_x = xp + dt * new_v
            if ti.static(len(effects) > 0):
                mp = particle_mass(P, materials, b, p)
                for e in ti.static(effects):
                    if e.active_flag[b] != 0:
                        new_x, new_v = e.apply_particle(b, p, new_x, new_v, mp, dt, t, alpha)
            P.v[b, p] = new_v
            P.C[b, p] = new_C
            P.x[b, p] = new_x


def build_substep(P, G, materials: list, grid_effects: list, particle_effects: list, geo):
    """One kernel per substep running the recipe: clear grid, P2G, grid effects, G2P, particle effects."""

    @ti.kernel
    def substep(dt: ti.f32, t: ti.f32, alpha: ti.f32):
        clear_grid(G)
        p2g(P, G, materials, geo, dt)
        grid_update(G, grid_effects, geo, dt, t, alpha)
        g2p(P, G, materials, particle_effects, geo, dt, t, alpha)

    return substep


def build_stages(P, G, materials: list, grid_effects: list, particle_effects: list, geo) -> dict:
    """The same stages as separate kernels (tests and diagnosis inspect the grid between them)."""

    @ti.kernel
    def k_clear_grid():
        clear_grid(G)

    @ti.kernel
    def k_p2g(dt: ti.f32):
        p2g(P, G, materials, geo, dt)

    @ti.kernel
    def k_grid_update(dt: ti.f32, t: ti.f32, alpha: ti.f32):
        grid_update(G, grid_effects, geo, dt, t, alpha)

    @ti.kernel
    def k_g2p(dt: ti.f32, t: ti.f32, alpha: ti.f32):
        g2p(P, G, materials, particle_effects, geo, dt, t, alpha)

    return {"clear_grid": k_clear_grid, "p2g": k_p2g, "grid_update": k_grid_update, "g2p": k_g2p}


@ti.func
def _nonfinite(a):
    # exponent bits all set <=> inf or NaN; a bit test, immune to fast-math assumptions
    return (ti.bit_cast(a, ti.u32) & ti.u32(0x7F800000)) == ti.u32(0x7F800000)


@ti.func
def _vec_nonfinite(v):
    bad = 0
    for i in ti.static(range(3)):
        if _nonfinite(v[i]):
            bad = 1
    return bad


@ti.func
def _mat_nonfinite(M):
    bad = 0
    for i, j in ti.static(ti.ndrange(3, 3)):
        if _nonfinite(M[i, j]):
            bad = 1
    return bad


def build_check(P, geo, report):
    """Per scene, into report [B, 9] i32 (one field: the host reads it with one transfer): [0:4]
    counts and [4:8] first particle of non-finite x / v / F and of particles outside the
    stencil-safe box [lo + dx, lo + (res - 2) dx]; [8] the largest particle speed as float32 bits
    (atomic_max on the bits of non-negative floats orders them as the floats)."""

    @ti.kernel
    def check():
        for b, q in report:
            report[b, q] = 0
            if q >= 4 and q < 8:
                report[b, q] = 2147483647
        for i in range(P.B * P.hi[None]):
            b, p = particle_at(P, i)
            if P.active[b, p] != 0:
                xp = P.x[b, p]
                vp = P.v[b, p]
                flags = ti.Vector([_vec_nonfinite(xp), _vec_nonfinite(vp), _mat_nonfinite(P.F[b, p]), 0])
                fx = (xp - ti.Vector(geo.lo)) * geo.inv_dx
                for d in ti.static(range(3)):
                    if not (fx[d] >= 1.0 and fx[d] <= geo.res[d] - 2.0):  # also true for NaN
                        flags[3] = 1
                for q in ti.static(range(4)):
                    if flags[q] != 0:
                        ti.atomic_add(report[b, q], 1)
                        ti.atomic_min(report[b, 4 + q], p)
                if flags[1] == 0:
                    ti.atomic_max(report[b, 8], ti.bit_cast(vp.norm(), ti.i32))

    return check
