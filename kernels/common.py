"""Particle kinds, solver constants and the MPS weight function, shared by every kernel."""

import warp as wp

# Particle kinds. Each kernel selects the kinds it acts on and sums over with a bit mask
# (1 << kind), so one kind array serves every pass.
FLUID = wp.constant(0)
WALL = wp.constant(1)
DUMMY = wp.constant(2)
RETIRED = wp.constant(3)

MASK_FLUID = wp.constant(1 << 0)
MASK_WALL = wp.constant(1 << 1)
MASK_DUMMY = wp.constant(1 << 2)
MASK_FLUID_WALL = wp.constant((1 << 0) | (1 << 1))
MASK_PRESENT = wp.constant((1 << 0) | (1 << 1) | (1 << 2))

# Gradient forms (METHOD.md, step 4).
GRADIENT_SYMMETRIC = wp.constant(0)
GRADIENT_PMIN = wp.constant(1)

# Slots of the int32 status array that kernels raise and the host reads once per frame.
STATUS_MARGIN_COUNT = wp.constant(0)
STATUS_MARGIN_PARTICLE = wp.constant(1)
STATUS_MARGIN_STEP = wp.constant(2)
STATUS_ESCAPED_COUNT = wp.constant(3)
STATUS_ESCAPED_PARTICLE = wp.constant(4)
STATUS_ESCAPED_STEP = wp.constant(5)
STATUS_NAN_COUNT = wp.constant(6)
STATUS_NAN_PARTICLE = wp.constant(7)
STATUS_NAN_STEP = wp.constant(8)
STATUS_STEP = wp.constant(9)
STATUS_SIZE = 10

# Pairs closer than this fraction of l0 are treated as coincident and skipped: w(r) = re/r - 1
# is singular at r = 0 and the pair has no direction there. The collision pass separates
# particles long before they get this close.
COINCIDENT_FRACTION = 1.0e-6

# The neighbour lists hold the pairs within re + this x l0 at r*, so that the next step's
# viscosity pass, at positions that moved by the pressure correction (and collisions) since,
# can read them too: valid while no particle moved more than half of it (a step in which one
# did reads the grid instead). dam_break_3d at l0 = 0.01 m: a step's largest move is 0.011 l0 in
# the median step and 0.086 l0 at most; 7.6 % of its steps move one more than 0.025 l0.
LIST_SKIN = 0.05


@wp.struct
class Constants:
    """Scene constants precomputed on the host (Model), passed to every neighbour pass."""

    dim: int
    l0: float
    re: float
    re2: float
    n0: float
    inv_n0: float
    lambda0: float
    coincident2: float
    r_cap: float  # w and the gradient's w / r^2 are taken at max(r, r_cap) [m]; 0: exact
    r_cap2: float  # r_cap^2 [m^2]
    inv_r_cap: float  # 1 / r_cap [1/m] (float32's largest for r_cap = 0)
    rho: float
    inv_rho: float
    pressure_coeff: float  # c^2 rho / n0 [Pa]
    nu: float
    laplacian_coeff: float  # 2 d / (lambda0 n0)
    gradient_coeff: float  # d / n0
    gravity: wp.vec3
    gradient_form: int
    collision2: float  # (collision distance)^2 [m^2]
    collision_reach: float  # collision distance + 0.2 l0: how far the collision pass must look [m]
    restitution: float
    margin2: float  # (0.2 l0)^2: the displacement a step may make before the grid is stale
    list_reach: float  # re + LIST_SKIN l0: the pairs the neighbour lists hold [m]
    list_reach2: float
    list_drift2: float  # (LIST_SKIN l0 / 2)^2: a move beyond it since r* makes the lists stale
    box_lo: wp.vec3
    box_hi: wp.vec3
    # the dense grid's cells (of side re + 0.2 l0), by which the lists' staleness is kept
    grid_origin: wp.vec3
    grid_inv_cell: float
    grid_dims: wp.vec3i


@wp.func
def weight(r: float, re: float) -> float:
    """MPS weight w(r) = re / r - 1 for 0 < r < re (METHOD.md); callers guard r -> 0."""
    if r >= re:
        return 0.0
    return re / r - 1.0


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return true;
#else
return false;
#endif
""")
def on_cuda() -> bool:
    """True in code compiled for a CUDA device, False on the CPU: a constant that each compiler
    folds, for the few places where the two devices take different arithmetic."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return rsqrtf(x);
#else
return 1.0f / sqrtf(x);
#endif
""")
def rsqrt_approx(x: float) -> float:
    """1 / sqrt(x): on CUDA the hardware's reciprocal square root (rsqrtf, within 2 ulp; one
    instruction where sqrt and a division take two multi-instruction IEEE sequences)."""
    ...


@wp.func
def pair_weight(c: Constants, r2: float) -> float:
    """w(max(r, r_cap)) of a pair within re (r^2 < re^2), from r^2. The CPU takes weight()'s exact
    arithmetic; CUDA re / r as re rsqrt(r^2), to float32 rounding the same (never below 0)."""
    if on_cuda():
        return wp.max(c.re * rsqrt_approx(wp.max(r2, c.r_cap2)) - 1.0, 0.0)
    return weight(wp.max(wp.sqrt(r2), c.r_cap), c.re)


@wp.func_native("""
#if defined(__CUDA_ARCH__)
const float* p = (const float*)(x.data) + 3 * (long long)j;
return wp::vec3(__ldg(p), __ldg(p + 1), __ldg(p + 2));
#else
return x.data[j];
#endif
""")
def load_position(x: wp.array[wp.vec3], j: int) -> wp.vec3:
    """x[j] of a contiguous array (every array the solver allocates) that the kernel only reads,
    0 <= j < len(x): on CUDA through the read-only data cache (__ldg), and without the bounds
    arithmetic of x[j] (negative indices, a run-time stride). Hot loops load candidates so."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
const float4 v = __ldg((const float4*)(x4.data) + j);
return wp::vec3(v.x, v.y, v.z);
#else
if (x4.data) {
    const float* p = (const float*)(x4.data) + 4 * (long long)j;
    return wp::vec3(p[0], p[1], p[2]);
}
return x.data[j];
#endif
""")
def load_candidate(x4: wp.array[wp.vec4], x: wp.array[wp.vec3], j: int) -> wp.vec3:
    """x[j] of a pass's candidate positions, where the CUDA step also keeps them padded to 16 bytes
    (Solver.set_padded_copies; x4[j] = (x[j], 0), both contiguous, read-only in the kernel,
    0 <= j < len(x)): on CUDA one 16-byte load through the read-only data cache instead of three
    4-byte ones. A warp's 32 candidates lie scattered over a few cache lines, and each load
    instruction costs an L1 access per line, so three loads should cost three times the one's (yet
    on an H100 the step measured 0.3-4 % slower with the copies). On the CPU, which keeps no padded
    copies, x (or x4 where a test gives the solver them: tests/test_neighbor_list.py)."""
    ...


@wp.func
def pad4(x: wp.vec3) -> wp.vec4:
    """(x, 0): a position as the padded arrays that load_candidate reads hold it."""
    return wp.vec4(x[0], x[1], x[2], 0.0)


@wp.func
def in_mask(kind: int, mask: int) -> bool:
    return ((1 << kind) & mask) != 0


@wp.func
def cell_at(q: wp.vec3, dims: wp.vec3i) -> wp.vec3i:
    """The cell holding q (in cell units from the grid's origin), taken into the grid (a position
    outside it is the checks' business)."""
    return wp.vec3i(
        wp.clamp(int(wp.floor(q[0])), 0, dims[0] - 1),
        wp.clamp(int(wp.floor(q[1])), 0, dims[1] - 1),
        wp.clamp(int(wp.floor(q[2])), 0, dims[2] - 1),
    )


@wp.func
def cell_index(k: wp.vec3i, dims: wp.vec3i) -> int:
    """The flat index of cell k (x fastest)."""
    return (k[2] * dims[1] + k[1]) * dims[0] + k[0]


@wp.func
def cell_of(c: Constants, x: wp.vec3) -> wp.vec3i:
    """The grid cell holding position x [m] (see cell_at)."""
    return cell_at((x - c.grid_origin) * c.grid_inv_cell, c.grid_dims)
