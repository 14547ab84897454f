"""The physics of each explicit MPS pass, written once as per-pair and per-particle functions.

Every neighbour pass is three ``@wp.func``s over a data struct: ``init`` (the accumulator of
particle i), ``pair`` (what neighbour j adds), ``finish`` (what particle i writes). The
neighbour iteration that calls them (all pairs, dense cell grid or hash grid; particle loop or
cell loop) lives in :mod:`mpswarp.kernels.neighbors`, so the physics is not copied per grid.
"""

import warp as wp

from .common import (
    FLUID,
    GRADIENT_SYMMETRIC,
    STATUS_MARGIN_COUNT,
    STATUS_MARGIN_PARTICLE,
    STATUS_MARGIN_STEP,
    STATUS_STEP,
    Constants,
    cell_index,
    cell_of,
    load_candidate,
    on_cuda,
    pad4,
    pair_weight,
    rsqrt_approx,
)


@wp.func
def flag_margin(status: wp.array(dtype=wp.int32), particle_id: int, disp2: float, margin2: float):
    """Record a particle that moved further than the grid margin (0.2 l0) within one step."""
    if disp2 > margin2:
        wp.atomic_add(status, STATUS_MARGIN_COUNT, 1)
        wp.atomic_min(status, STATUS_MARGIN_PARTICLE, particle_id)
        wp.atomic_min(status, STATUS_MARGIN_STEP, status[STATUS_STEP])


@wp.func
def mark_stale(c: Constants, stale: wp.array(dtype=wp.int32), x_build: wp.vec3):
    """Mark the 3^d cells around the build cell of x_build stale: 27 offsets clamped into the
    grid (in 2D and at the grid's faces some cells twice), in one loop of fixed length. Three
    loops with bounds from the cell made the CPU's step 17 % slower, fast particle or not
    (dam_break_2d: 0.95 against 0.81 ms)."""
    k = cell_of(c, x_build)
    n = c.grid_dims
    for t in range(27):
        kx = wp.clamp(k[0] + t % 3 - 1, 0, n[0] - 1)
        ky = wp.clamp(k[1] + (t // 3) % 3 - 1, 0, n[1] - 1)
        kz = wp.clamp(k[2] + t // 9 - 1, 0, n[2] - 1)
        stale[cell_index(wp.vec3i(kx, ky, kz), n)] = 1


@wp.func
def flag_drift(c: Constants, status: wp.array(dtype=wp.int32), stale: wp.array(dtype=wp.int32), particle_id: int,
               x_build: wp.vec3, x_new: wp.vec3):
    """Check a particle's move from r* (x_build), where the step's grid and lists were built:
    beyond the grid margin it is an error; beyond half the lists' skin, the particles now within
    re of it may be missing from its list and it from theirs. Those lie in the 3^d cells around
    its build cell (within re of it, and it within the margin of x_build: within one cell side),
    so it marks them stale: the next step's viscosity pass reads the grid for the particles in
    marked cells and the lists for the others. A pair of unmarked particles moved less than the
    skin in all, and so is listed if within re. Every writer writes 1: no race to lose."""
    disp = x_new - x_build
    disp2 = wp.dot(disp, disp)
    flag_margin(status, particle_id, disp2, c.margin2)
    if disp2 > c.list_drift2:
        mark_stale(c, stale, x_build)


# --- Step 1: viscosity (seed eq. 7) and the explicit prediction (seed eq. 6) -----------------
# At the step's start positions, over the grid and lists of the last step (built at its r*).


@wp.struct
class PredictData:
    u: wp.array(dtype=wp.vec3)
    ids: wp.array(dtype=wp.int32)
    x_star: wp.array(dtype=wp.vec3)
    u_star: wp.array(dtype=wp.vec3)
    status: wp.array(dtype=wp.int32)
    dt: float
    # the state's positions and velocities padded, as the last step wrote them (CUDA with the
    # padded copies; empty for a state that step did not write, or without them): common.load_candidate
    x4: wp.array(dtype=wp.vec4)
    u4: wp.array(dtype=wp.vec4)


@wp.func
def predict_particle(c: Constants, d: PredictData, i: int, xi: wp.vec3, lap_u: wp.vec3):
    """u* = u + (nu <lap u> + g) dt and r* = r + u* dt (seed eq. 6); a move beyond 0.2 l0 is an
    error (the velocity Courant limit, which the grid margin is)."""
    u_star = d.u[i] + (c.nu * lap_u + c.gravity) * d.dt
    step = u_star * d.dt
    d.u_star[i] = u_star
    d.x_star[i] = xi + step
    flag_margin(d.status, d.ids[i], wp.dot(step, step), c.margin2)


@wp.func
def viscosity_init(c: Constants, d: PredictData, i: int) -> wp.vec3:
    return wp.vec3(0.0)


@wp.func
def viscosity_pair(
    c: Constants, d: PredictData, i: int, j: int, xij: wp.vec3, r2: float, acc: wp.vec3
) -> wp.vec3:
    uj = wp.vec3()
    if d.u4.shape[0] != 0:
        uj = load_candidate(d.u4, d.u, j)
    else:
        uj = d.u[j]
    return acc + (uj - d.u[i]) * pair_weight(c, r2)


@wp.func
def viscosity_finish(c: Constants, d: PredictData, i: int, xi: wp.vec3, acc: wp.vec3):
    predict_particle(c, d, i, xi, c.laplacian_coeff * acc)


# --- Steps 2 and 3: number density (seed eq. 9) and equation of state (seed eq. 8) ----------


@wp.struct
class DensityData:
    n: wp.array(dtype=float)
    p: wp.array(dtype=float)
    x4: wp.array(dtype=wp.vec4)  # r* padded (the CUDA step's padded copies; else empty): common.load_candidate


@wp.func
def density_init(c: Constants, d: DensityData, i: int) -> float:
    return 0.0


@wp.func
def density_pair(
    c: Constants, d: DensityData, i: int, j: int, xij: wp.vec3, r2: float, acc: float
) -> float:
    return acc + pair_weight(c, r2)


@wp.func
def density_finish(c: Constants, d: DensityData, i: int, xi: wp.vec3, acc: float):
    d.n[i] = acc
    # Below n0 the particle is at the free surface (or in tension): no negative pressure.
    d.p[i] = wp.max(c.pressure_coeff * (acc - c.n0), 0.0)


# --- Minimum pressure over the neighbourhood, for the (P_j - P_min,i) gradient --------------


@wp.struct
class PminData:
    p: wp.array(dtype=float)
    p_min: wp.array(dtype=float)
    x4: wp.array(dtype=wp.vec4)  # r* padded, as DensityData.x4


@wp.func
def pmin_init(c: Constants, d: PminData, i: int) -> float:
    return d.p[i]


@wp.func
def pmin_pair(c: Constants, d: PminData, i: int, j: int, xij: wp.vec3, r2: float, acc: float) -> float:
    return wp.min(acc, d.p[j])


@wp.func
def pmin_finish(c: Constants, d: PminData, i: int, xi: wp.vec3, acc: float):
    d.p_min[i] = acc


# --- Steps 4 and 5: pressure gradient (seed eq. 10) and correction (seed eq. 11) ------------


@wp.struct
class GradientData:
    p: wp.array(dtype=float)
    p_min: wp.array(dtype=float)
    u_star: wp.array(dtype=wp.vec3)
    ids: wp.array(dtype=wp.int32)
    x_out: wp.array(dtype=wp.vec3)
    u_out: wp.array(dtype=wp.vec3)
    status: wp.array(dtype=wp.int32)
    stale: wp.array(dtype=wp.int32)
    dt: float
    x4: wp.array(dtype=wp.vec4)  # r* padded, as DensityData.x4
    # x_out and u_out padded: x_out for the collision pass, both for the next step's viscosity
    # pass where x_out is the step's final state (no collision model); empty: not kept
    x4_out: wp.array(dtype=wp.vec4)
    u4_out: wp.array(dtype=wp.vec4)


@wp.func
def gradient_init(c: Constants, d: GradientData, i: int) -> wp.vec3:
    return wp.vec3(0.0)


@wp.func
def gradient_pair(
    c: Constants, d: GradientData, i: int, j: int, xij: wp.vec3, r2: float, acc: wp.vec3
) -> wp.vec3:
    dp = float(0.0)
    if c.gradient_form == GRADIENT_SYMMETRIC:
        dp = d.p[j] + d.p[i]
    else:
        dp = d.p[j] - d.p_min[i]
    # Near-coincident pairs: w / r^2 -> w(r_cap) / (r r_cap) keeps the push bounded as r -> 0.
    if on_cuda():  # w(r_w) / (r r_w) = (re / r_w - 1) / (r_w r): one reciprocal square root
        inv_r = rsqrt_approx(r2)
        inv_rw = wp.min(inv_r, c.inv_r_cap)
        return acc + xij * (dp * (c.re * inv_rw - 1.0) * inv_rw * inv_r)
    # the CPU: (re - r_w) / (r r_w^2), one division (r_w < re: the pair is within re)
    r = wp.sqrt(r2)
    r_w = wp.max(r, c.r_cap)
    return acc + xij * (dp * (c.re - r_w) / (r * r_w * r_w))


@wp.func
def gradient_finish(c: Constants, d: GradientData, i: int, xi: wp.vec3, acc: wp.vec3):
    du = (-d.dt * c.inv_rho * c.gradient_coeff) * acc
    x_new = xi + du * d.dt
    u_new = d.u_star[i] + du
    d.u_out[i] = u_new
    d.x_out[i] = x_new
    if d.x4_out.shape[0] != 0:
        d.x4_out[i] = pad4(x_new)
    if d.u4_out.shape[0] != 0:
        d.u4_out[i] = pad4(u_new)
    flag_drift(c, d.status, d.stale, d.ids[i], xi, x_new)  # xi is r*


# --- Step 6: short-range collision (METHOD.md, step 6) --------------------------------------


@wp.struct
class CollisionData:
    kind: wp.array(dtype=wp.int32)
    u: wp.array(dtype=wp.vec3)
    x_ref: wp.array(dtype=wp.vec3)  # r*
    ids: wp.array(dtype=wp.int32)
    x_out: wp.array(dtype=wp.vec3)
    u_out: wp.array(dtype=wp.vec3)
    status: wp.array(dtype=wp.int32)
    stale: wp.array(dtype=wp.int32)
    dt: float
    x4: wp.array(dtype=wp.vec4)  # the corrected positions padded, as DensityData.x4
    x4_out: wp.array(dtype=wp.vec4)  # x_out and u_out padded, for the next step's viscosity pass
    u4_out: wp.array(dtype=wp.vec4)


@wp.func
def collision_init(c: Constants, d: CollisionData, i: int) -> wp.vec3:
    return wp.vec3(0.0)


@wp.func
def collision_pair(
    c: Constants, d: CollisionData, i: int, j: int, xij: wp.vec3, r2: float, acc: wp.vec3
) -> wp.vec3:
    if r2 >= c.collision2:
        return acc
    normal = xij / wp.sqrt(r2)
    approach = wp.dot(d.u[i] - d.u[j], normal)
    if approach <= 0.0:
        return acc
    # Equal fluid masses share the impulse; a fixed wall takes none of it.
    share = float(1.0)
    if d.kind[j] == FLUID:
        share = 0.5
    return acc - normal * ((1.0 + c.restitution) * share * approach)


@wp.func
def collision_finish(c: Constants, d: CollisionData, i: int, xi: wp.vec3, acc: wp.vec3):
    x_new = xi + acc * d.dt
    u_new = d.u[i] + acc
    d.u_out[i] = u_new
    d.x_out[i] = x_new
    if d.x4_out.shape[0] != 0:
        d.x4_out[i] = pad4(x_new)
        d.u4_out[i] = pad4(u_new)
    flag_drift(c, d.status, d.stale, d.ids[i], d.x_ref[i], x_new)


# --- Neighbour count: a diagnostic, and the test of the neighbour sets ----------------------


@wp.struct
class CountData:
    count: wp.array(dtype=wp.int32)


@wp.func
def count_init(c: Constants, d: CountData, i: int) -> int:
    return 0


@wp.func
def count_pair(c: Constants, d: CountData, i: int, j: int, xij: wp.vec3, r2: float, acc: int) -> int:
    return acc + 1


@wp.func
def count_finish(c: Constants, d: CountData, i: int, xi: wp.vec3, acc: int):
    d.count[i] = acc
