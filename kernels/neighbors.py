"""Neighbour iteration: how particle i finds the j that a pass sums over.

The physics passes (:mod:`mpswarp.kernels.passes`) are combined here with one of three
neighbour sources and one of two loop orders:

- ``all-pairs``: every particle j (O(N^2)), the seed's "no search";
- ``dense``: a cell grid of side re + 0.2 l0 covering the simulation box, particles sorted by
  cell and, inside a cell, by which of its ``x_bins`` slabs along x they lie in. The cells of one
  x-row are contiguous in the sorted order, so the 3^d stencil is read as 3^(d-1) contiguous
  ranges; the slabs let each range be clipped to the part of the row within reach of i (the
  seed's cubes, minus the particles of a neighbouring cube that provably lie beyond reach):
  for a row at distance d_yz from i across y and z, only x within sqrt(reach^2 - d_yz^2) of i's,
  and no row at all where d_yz >= reach. On dam_break_3d's starting lattice a fluid particle
  reads 170 candidates instead of the 27 whole cubes' 315, for 31 neighbours within re;
- ``hash``: Warp's ``wp.HashGrid`` with the same cell side.

Where the grid is built: each step builds it once, at the temporary positions r*. The density,
P_min and gradient passes run at those positions, so they read candidates within re (padded
against the clip's rounding) only; the collision pass, at the corrected positions, within its
distance + the 0.2 l0 margin; the next step's viscosity pass, at that step's start positions,
within re + the margin (one cell side). With the neighbour lists (dense grid, particle loop) the
density pass lists each fluid particle's fluid and wall neighbours within re + LIST_SKIN l0, and
every other pass reads the lists (``_make_list_kernel`` says why they hold each pass's pairs).

With the split layout (``NeighborGrid.split``: the CPU's default, and CUDA's from
``solver.CUDA_SPLIT_MIN_PARTICLES`` on) the step's dense grid keeps the
walls and dummies, which never move, in fixed slots after the fluid's, in cell order from the
model on, with bin starts of their own built once; each step bins, sorts and gathers only the
fluid. A row is read as its fluid span, then its static span, and the static span is clipped at
re (padded) even where the fluid's needs the margin, since its particles never drift; a
particle with no static particle in its 3^d cells reads no static span. A wall's number density
from the other walls and the dummies is summed once; the step adds the fluid's part. Without it
(CUDA below that size) every particle is sorted each step and a row is one span.

Arithmetic and loads of the hot loops (``kernels/common.py``): on CUDA a pair's re / r and the
gradient's w / r^2 come from one hardware reciprocal square root (``pair_weight``,
``rsqrt_approx``) and candidate positions are read through the read-only data cache without
x[j]'s bounds arithmetic (``load_position``). Where the solver keeps padded copies
(``Solver.set_padded_copies``; off by default, slower on an H100) the passes over the lists and
the recording pass read them (and the viscosity pass j's velocity) as one 16-byte load
(``load_candidate``; the data structs' ``x4``). The CPU
keeps the exact IEEE forms and plain loads, bit for bit those of the plain expressions.

Loop orders: ``particle-loop`` (the textbook's: one thread per particle, which finds its cube and
loops over the neighbouring cubes) and ``cell-loop`` (the seed's proposal: for each cube, for each
particle in it, the neighbouring cubes; on the CPU device one kernel thread walks one cube's
particles, so they share the same neighbour cubes while they are hot in cache). On CUDA the cell
loop runs a group of lanes per cube, which share the neighbour cubes through L1, or, staged
(``_make_staged_kernel``), a thread block per run of cubes, which copies the neighbour cubes'
positions into shared memory first.

All kernels of one (grid, search) configuration are built into one Warp module, so a
configuration costs one compilation however many passes it has. Every pass kernel takes its
items (particles, or cubes for the cell loop) from a :class:`~mpswarp.kernels.team.Team`: one per
thread on CUDA. On the CPU device, where one launch runs on one thread, the solver's threads run
each pass at once, each writing only its own items' results: the passes over the lists loop over
ranges that the threads claim from each other (so particles of uneven cost even out between
them), the passes that read the grid take one item per task in a fixed range per thread
(``kernels/team.py`` says why).
"""

from typing import Any

import warp as wp

from . import passes
from .common import (
    FLUID,
    WALL,
    MASK_FLUID,
    MASK_FLUID_WALL,
    MASK_PRESENT,
    Constants,
    cell_at,
    cell_index,
    cell_of,
    in_mask,
    load_candidate,
    load_position,
)
from .team import Team, team_done, team_next

GRIDS = ("dense", "hash", "all-pairs")
SEARCHES = ("particle-loop", "cell-loop")

_MODULE_OPTIONS = {"enable_backward": False, "optimization_level": 3}
# CUDA: the passes over the lists read this many entries at a time (1, 2 or 4), the indices and
# positions first, so that their gathers overlap.
LIST_UNROLL = 4
# CUDA: the most registers a thread of a pass over the lists, and of the recording pass, may use
# (None: the compiler's choice, 53-69 and 64). These passes wait on gathers: more resident warps
# hide more of that than the few values the cap spills to L1 cost. On an NVIDIA H100 at 2.68M
# particles, the step from rest took 2.32 ms with neither, 1.91 with both (README, "Figures").
LIST_MAX_REGISTERS = 48
RECORD_MAX_REGISTERS = 56
# (The recording pass keeps a loop per row. One loop over all of a particle's spans, each opened
# when the last was read, needs fewer registers, 72 uncapped against 87, but made the step from
# rest at 2.68M particles 2.78 against 2.03 ms on an NVIDIA H100, and dam_break_2d's 1.05 against
# 0.81 ms on the CPU. Looking up each row's spans while the row before is read, so that their
# bin-start loads overlap its candidates, made it slower too: 1.78 against 1.70 ms from rest and
# 2.92 against 2.71 ms in mid-flow at 2.68M, 0.433 against 0.405 ms at 478k, NVIDIA H100; it
# spills more, 128 against 88 bytes at the cap of 56, and a cap of 64 did not help: 1.79 ms.
# Reading a span's candidates two or four at a time, their loads first (as the passes over the
# lists read theirs), made it slower still: 1.71 and 1.95 against 1.59 ms from rest, 3.25 and
# 3.69 against 2.54 ms in mid-flow at 2.68M particles, NVIDIA H200, the same run bit for bit.
# So did staging the list's stores in shared memory and making them once the scan is done, so
# that a warp's lanes store entry k together (in mid-flow the stores cost 0.46 ms of the pass's
# 1.26, benchmarks/pass_floor.py): 2.04 / 2.91 against 1.58 / 2.52 ms, H200. So did recording a
# second, near list for the collision pass (its pairs within the collision distance + 2 x 0.2 l0):
# that pass took half the time, 0.064 against 0.136 ms from rest, but this one 1.24 against 0.80,
# and the step 1.95 / 3.73 against 1.58 / 2.52 ms, H200; README, "Figures".)
# The CUDA module of the lists compiles without fused multiply-adds: with them the compiler fuses
# the unrolled loop's arithmetic otherwise than the grid loop's, and the lists' sums would differ
# from the grid's in the last bit (tests/test_neighbor_list.py holds them to bit for bit). That
# costs 1-2 % (NVIDIA H100, 2.68M particles: 2.03 against 1.99 ms per step from rest).
LIST_MODULE_FUSE_FP = False
# The kinds the neighbour lists hold: those every pass that reads them sums over (density, which
# records them, also sums the dummies, from the grid).
LIST_KINDS = MASK_FLUID_WALL

# A pass at the build positions reads candidates within re + this x l0: the clip's cell-unit
# arithmetic rounds at ~1e-4 l0, and no pair within re may fall outside it.
BUILD_REACH_PAD = 0.01


@wp.struct
class NeighborGrid:
    """Either neighbour structure, as the kernels see it (unused fields stay empty)."""

    hash_id: wp.uint64
    query_radius: float
    bin_start: wp.array[wp.int32]  # first sorted slot of each x-slab of each cell; [bins] = end
    sorted_index: wp.array[wp.int32]  # particle index at each sorted slot
    origin: wp.vec3
    inv_cell: float
    dims: wp.vec3i
    x_bins: int  # slabs per cell along x (1: cells only)
    row_dims: wp.vec2i  # rows of the sort across y and z (cells times the split)
    row_scale: wp.vec2  # rows per cell across y and z (1: rows of whole cells)
    row_width: wp.vec2  # 1 / row_scale: a row's width in cells
    clip: int  # 1: clip the stencil to reach; 0: every particle of the 3^d cubes (the seed's)
    in_cell_order: int  # 1: the particle arrays are in sorted order, slot k is particle k
    cell_lanes: int  # threads per cube in the cell loop
    particle_lanes: int  # threads per particle in the dense particle loop (1: no partial sums)
    partial_f: wp.array[float]  # partial sums of the lanes, particle_lanes per particle
    partial_v: wp.array[wp.vec3]
    partial_i: wp.array[wp.int32]
    # The step's neighbour lists (dense grid, particle loop, cell order): the density pass
    # records each fluid particle's fluid and wall neighbours within re + LIST_SKIN l0 at r*, in
    # the grid loop's reading order, for the passes after it and the next step's viscosity pass;
    # entry k of slot i at list_index[i * list_stride_i + k * list_stride_k] (slot-major on a
    # GPU: coalesced).
    list_index: wp.array[wp.int32]
    list_count: wp.array[wp.int32]  # true count: above list_capacity the passes read the grid
    # Per cell: 1 within one cell of the build cell of a particle that moved more than
    # LIST_SKIN l0 / 2 since the lists' r* (everywhere while there are no lists): the viscosity
    # pass reads the grid for the particles in it (passes.flag_drift). Raised by the last passes
    # of a step, cleared after the next step's viscosity pass.
    list_stale: wp.array[wp.int32]
    list_capacity: int
    list_stride_i: int
    list_stride_k: int
    # With wall_skip: 1 for each cell holding a fluid particle at the build (cleared every
    # step), and the density pass leaves out the walls with no such cell among their 3^d.
    cell_fluid: wp.array[wp.int32]
    wall_skip: int
    # The step's split layout (split = 1): the fluid particles take slots [0, fluid_count) and
    # are binned and sorted every step, with their bins' starts in bin_start[0:part_stride]; the
    # walls and dummies, which never move, keep slots [fluid_count, N) in cell order from the
    # model on, with their bins' starts in bin_start[part_stride:]. A row is then read as its
    # fluid span, then its static span. split = 0: one sort of every particle (diagnostics).
    split: int
    fluid_count: int
    part_stride: int  # bins + 1
    # Number density of each wall from the other walls and the dummies, summed once (they never
    # move); the step's density pass adds the fluid's part to it (static_pass = 1: summing it).
    static_n: wp.array[float]
    static_pass: int
    # 1 for each cell with a wall or dummy among its 3^d: a particle elsewhere reads no static span.
    static_near: wp.array[wp.int32]


class PassSpec:
    """One neighbour pass: its data struct, accumulator type, funcs and particle masks."""

    def __init__(self, name, data_type, acc_type, init, pair, finish, targets, sources, reach="moved",
                 combine="add", records=False, static_sums=False):
        self.name = name
        # In the split layout a wall target starts from its summed static part (Solver.static_n)
        # and reads only the fluid.
        self.static_sums = static_sums
        # With neighbour lists: this pass records each fluid particle's list (_make_record_kernel).
        self.records = records
        # How the partial results of a particle's lanes combine (their init is the identity of
        # "add"; "min" takes init on every lane, which min leaves unchanged).
        self.combine = combine
        # How far from i the pass reads the build positions of its candidates:
        # "moved": re + the 0.2 l0 margin (one cell side), for a pass at positions that moved since
        #   the build (the viscosity pass, at the step's start, over the last step's grid);
        # "build": re (padded, BUILD_REACH_PAD), for a pass at the build positions themselves
        #   (r*: the density, P_min and gradient passes): no candidate beyond re is a neighbour;
        # "collision": the collision distance + the margin (the collision model at the corrected
        #   positions), mostly 2 cells per axis instead of 3.
        if reach not in ("moved", "build", "collision"):
            raise ValueError(f"unknown reach {reach!r}")
        self.reach = reach
        self.data_type = data_type
        self.acc_type = acc_type
        self.init = init
        self.pair = pair
        self.finish = finish
        self.targets = targets
        self.sources = sources


PASSES = (
    # seed eq. 7 + eq. 6: fluid i, over fluid and wall j (dummies only fill number density)
    PassSpec("viscosity", passes.PredictData, wp.vec3, passes.viscosity_init,
             passes.viscosity_pair, passes.viscosity_finish, MASK_FLUID, MASK_FLUID_WALL),
    # seed eq. 9 + eq. 8: fluid and wall i, over every present particle
    PassSpec("density", passes.DensityData, float, passes.density_init,
             passes.density_pair, passes.density_finish, MASK_FLUID_WALL, MASK_PRESENT, reach="build",
             records=True, static_sums=True),
    PassSpec("pmin", passes.PminData, float, passes.pmin_init,
             passes.pmin_pair, passes.pmin_finish, MASK_FLUID, MASK_FLUID_WALL, reach="build", combine="min"),
    # seed eq. 10 + eq. 11
    PassSpec("gradient", passes.GradientData, wp.vec3, passes.gradient_init,
             passes.gradient_pair, passes.gradient_finish, MASK_FLUID, MASK_FLUID_WALL, reach="build"),
    PassSpec("collision", passes.CollisionData, wp.vec3, passes.collision_init,
             passes.collision_pair, passes.collision_finish, MASK_FLUID, MASK_FLUID_WALL, reach="collision"),
    PassSpec("count", passes.CountData, int, passes.count_init,
             passes.count_pair, passes.count_finish, MASK_PRESENT, MASK_PRESENT, reach="build"),
)


def _make_visit_at(spec, check_kind=True):
    """i's visit of candidate j at its position xj (already loaded). ``check_kind=False``: j is
    known to be a source (a listed neighbour: the lists hold only LIST_KINDS), so its kind is
    not loaded."""
    pair = spec.pair
    data_type = spec.data_type
    acc_type = spec.acc_type
    sources = spec.sources

    @wp.func(inline=True)
    def visit_at(
        c: Constants,
        d: data_type,
        kind: wp.array[wp.int32],
        i: int,
        xi: wp.vec3,
        j: int,
        xj: wp.vec3,
        acc: acc_type,
    ) -> acc_type:
        if j != i:
            xij = xj - xi
            r2 = wp.dot(xij, xij)
            # Distance first: most candidates of the 3^d stencil lie beyond re, and their kind
            # need not be loaded at all.
            if r2 < c.re2 and r2 > c.coincident2:
                if wp.static(not check_kind):
                    return pair(c, d, i, j, xij, r2, acc)
                elif in_mask(kind[j], sources):
                    return pair(c, d, i, j, xij, r2, acc)
        return acc

    return visit_at


def _make_visit(spec, check_kind=True):
    """i's visit of candidate j (see _make_visit_at)."""
    visit_at = _make_visit_at(spec, check_kind)
    data_type = spec.data_type
    acc_type = spec.acc_type

    @wp.func
    def visit(
        c: Constants,
        d: data_type,
        x: wp.array[wp.vec3],
        kind: wp.array[wp.int32],
        i: int,
        xi: wp.vec3,
        j: int,
        acc: acc_type,
    ) -> acc_type:
        return visit_at(c, d, kind, i, xi, j, load_position(x, j), acc)

    return visit


@wp.func
def stencil_rows(g: NeighborGrid, q: wp.vec3, rc: float) -> wp.vec4i:
    """The rows (y0, y1, z0, z1, inclusive) within rc of q (cell units) across y and z."""
    qy = q[1] * g.row_scale[0]
    qz = q[2] * g.row_scale[1]
    ry = rc * g.row_scale[0]
    rz = rc * g.row_scale[1]
    return wp.vec4i(
        wp.max(int(wp.floor(qy - ry)), 0), wp.min(int(wp.floor(qy + ry)), g.row_dims[0] - 1),
        wp.max(int(wp.floor(qz - rz)), 0), wp.min(int(wp.floor(qz + rz)), g.row_dims[1] - 1),
    )


@wp.func
def row_bins(g: NeighborGrid, q: wp.vec3, rc: float, ky: int, kz: int) -> wp.vec2i:
    """The bins [first, end) of row (ky, kz) that lie within rc of q (cell units); (0, 0) if none.

    Clipped: only the x-slabs within sqrt(rc^2 - d_yz^2) of q, none where d_yz >= rc; unclipped
    (``g.clip == 0``): the whole cells within rc along x.
    """
    qy = q[1] * g.row_scale[0]
    qz = q[2] * g.row_scale[1]
    dz = wp.max(wp.max(float(kz) - qz, qz - float(kz + 1)), 0.0) * g.row_width[1]
    dy = wp.max(wp.max(float(ky) - qy, qy - float(ky + 1)), 0.0) * g.row_width[0]
    h2 = rc * rc - dy * dy - dz * dz
    if g.clip == 0:
        h2 = rc * rc
    if h2 <= 0.0:
        return wp.vec2i(0, 0)
    h = wp.sqrt(h2)
    fb = float(g.x_bins)
    bins_x = g.dims[0] * g.x_bins
    b0 = wp.max(int(wp.floor((q[0] - h) * fb)), 0)
    b1 = wp.min(int(wp.floor((q[0] + h) * fb)), bins_x - 1)
    if b0 > b1:
        return wp.vec2i(0, 0)
    row = (kz * g.row_dims[0] + ky) * bins_x
    return wp.vec2i(row + b0, row + b1 + 1)


@wp.func
def slot_particle(g: NeighborGrid, k: int) -> int:
    """The particle at sorted slot k: k itself once the particles are in cell order."""
    j = k
    if g.in_cell_order == 0:
        j = g.sorted_index[k]
    return j


@wp.func
def part_span(g: NeighborGrid, part: int, bins: wp.vec2i) -> wp.vec2i:
    """The sorted slots [start, end) of bins [first, end) in part 0 (the sorted particles; in the
    split layout the fluid) or part 1 (the split layout's walls and dummies)."""
    o = part * g.part_stride
    return wp.vec2i(g.bin_start[o + bins[0]], g.bin_start[o + bins[1]])


@wp.func
def fluid_near(g: NeighborGrid, xi: wp.vec3) -> bool:
    """Whether a cell of the 3^d around xi held a fluid particle at the build.

    The gradient reads a wall's pressure from fluid particles within re of it at r*, where the grid
    is built, so within one cell side (re + 0.2 l0), so from these cells only. Three loops that
    return at the first such cell: mark_stale's form (one loop of 27 clamped offsets) made the
    CPU's step slower here, dam_break_2d 0.87 against 0.82 ms and dam_break_3d 27.1 against 25.2
    ms (2-core AMD EPYC), since most walls near the fluid find it in their first cells.
    """
    q = (xi - g.origin) * g.inv_cell
    cx = int(wp.floor(q[0]))
    cy = int(wp.floor(q[1]))
    cz = int(wp.floor(q[2]))
    for kz in range(wp.max(cz - 1, 0), wp.min(cz + 1, g.dims[2] - 1) + 1):
        for ky in range(wp.max(cy - 1, 0), wp.min(cy + 1, g.dims[1] - 1) + 1):
            row = (kz * g.dims[1] + ky) * g.dims[0]
            for kx in range(wp.max(cx - 1, 0), wp.min(cx + 1, g.dims[0] - 1) + 1):
                if g.cell_fluid[row + kx] != 0:
                    return True
    return False


@wp.func
def statics_near(g: NeighborGrid, q: wp.vec3) -> bool:
    """Whether a wall or dummy lies in the 3^d cells around q (cell units): the split layout's
    static spans within reach (at most one cell side) of q can hold a particle only then."""
    return g.static_near[cell_index(cell_at(q, g.dims), g.dims)] != 0


def _make_reach(reach):
    """How far from i the pass looks for neighbours' build positions [m] (``PassSpec.reach``):
    for the particles binned at this step's build, and for the split layout's walls and dummies,
    which never move and so need no margin."""

    @wp.func
    def pass_reach(g: NeighborGrid, c: Constants) -> float:
        if wp.static(reach == "collision"):
            return c.collision_reach
        if wp.static(reach == "build"):  # padded against the clip's float rounding
            return c.re + BUILD_REACH_PAD * c.l0
        return g.query_radius

    @wp.func
    def static_reach(g: NeighborGrid, c: Constants) -> float:
        if wp.static(reach == "collision"):
            return wp.sqrt(c.collision2) + BUILD_REACH_PAD * c.l0
        return c.re + BUILD_REACH_PAD * c.l0

    return pass_reach, static_reach


def _make_parts(spec):
    """Which parts of the split layout target i reads in the dense grid, [first_part, parts) (0:
    the fluid's spans, 1: the walls' and dummies'), and its sum ``acc`` so far (lane ``lane`` of
    its lanes) with a wall's static part, if summed once, added."""
    acc_type = spec.acc_type
    static_sums = spec.static_sums

    @wp.func
    def start_parts(g: NeighborGrid, i: int, q: wp.vec3, lane: int, acc: acc_type):
        first_part = int(0)
        parts = 1 + g.split
        if wp.static(static_sums):
            if g.split != 0 and i >= g.fluid_count:  # a wall: its static part is summed once
                if g.static_pass != 0:  # summing it: the walls and dummies only
                    first_part = 1
                else:
                    parts = 1
                    if lane == 0:
                        acc = acc + g.static_n[i]
        if parts > 1 and first_part == 0:
            if not statics_near(g, q):  # most of the fluid: one span per row
                parts = 1
        return first_part, parts, acc

    return start_parts


def _make_process(spec, grid):
    """The per-particle body of a pass: i's sum over its neighbours (lane ``lane`` of ``lanes``)."""
    visit = _make_visit(spec)
    pass_reach, static_reach = _make_reach(spec.reach)
    init = spec.init
    data_type = spec.data_type
    acc_type = spec.acc_type
    static_sums = spec.static_sums
    same_reach = spec.reach == "build"

    if grid == "dense":

        @wp.func
        def visit_span(
            g: NeighborGrid, c: Constants, d: data_type, x: wp.array[wp.vec3], kind: wp.array[wp.int32],
            i: int, xi: wp.vec3, span: wp.vec2i, acc: acc_type,
        ) -> acc_type:
            k = span[0]
            while k < span[1]:  # (a range() loop also tests its step's sign every iteration)
                j = k
                if g.in_cell_order == 0:
                    j = g.sorted_index[k]
                acc = visit(c, d, x, kind, i, xi, j, acc)
                k += 1
            return acc

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int, lane: int, lanes: int,
        ) -> acc_type:
            xi = x[i]
            acc = init(c, d, i)
            # Everything in cell units. Only j's drift since the build needs the margin, so the
            # reach re + 0.2 l0 is one cell side: 3 cells per axis, fewer once clipped. The split
            # layout's walls and dummies never drift: their reach has no margin.
            q = (xi - g.origin) * g.inv_cell
            rc = pass_reach(g, c) * g.inv_cell
            rs = static_reach(g, c) * g.inv_cell
            rows = stencil_rows(g, q, rc)
            # (_make_parts's body, kept inline here: the passes over the lists inline this function
            # as their fallback, and through the helper ptxas allots them other registers and
            # spills, gradient_list 160/208 bytes against 152/200, untimed on a GPU)
            first_part = int(0)
            parts = 1 + g.split
            if wp.static(static_sums):
                if g.split != 0 and i >= g.fluid_count:  # a wall: its static part is summed once
                    if g.static_pass != 0:  # summing it: the walls and dummies only
                        first_part = 1
                    else:
                        parts = 1
                        if lane == 0:
                            acc = acc + g.static_n[i]
            if parts > 1 and first_part == 0:
                if not statics_near(g, q):  # most of the fluid: one span per row
                    parts = 1
            r = int(0)  # rows in turn: lane l of a particle's lanes reads rows l, l + lanes, ...
            for kz in range(rows[2], rows[3] + 1):
                for ky in range(rows[0], rows[1] + 1):
                    take = True
                    if lanes > 1:  # no integer modulo on the default path
                        take = r % lanes == lane
                    if take:
                        bins = row_bins(g, q, rc, ky, kz)
                        if first_part == 0:
                            acc = visit_span(g, c, d, x, kind, i, xi, part_span(g, 0, bins), acc)
                        if parts > 1:
                            if wp.static(not same_reach):
                                bins = row_bins(g, q, rs, ky, kz)
                            acc = visit_span(g, c, d, x, kind, i, xi, part_span(g, 1, bins), acc)
                    r += 1
            return acc

    elif grid == "hash":

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int, lane: int, lanes: int,
        ) -> acc_type:
            xi = x[i]
            acc = init(c, d, i)
            if lane == 0:  # one query per particle: the other lanes, if any, add nothing
                query = wp.hash_grid_query(g.hash_id, xi, pass_reach(g, c))
                j = int(0)
                while wp.hash_grid_query_next(query, j):
                    acc = visit(c, d, x, kind, i, xi, j, acc)
            return acc

    elif grid == "all-pairs":

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int, lane: int, lanes: int,
        ) -> acc_type:
            xi = x[i]
            acc = init(c, d, i)
            for j in range(lane, x.shape[0], lanes):
                acc = visit(c, d, x, kind, i, xi, j, acc)
            return acc

    else:
        raise ValueError(f"unknown grid {grid!r}; expected one of {GRIDS}")
    return process


@wp.func
def _store_partial(g: NeighborGrid, k: int, acc: float):
    g.partial_f[k] = acc


@wp.func
def _store_partial(g: NeighborGrid, k: int, acc: wp.vec3):
    g.partial_v[k] = acc


@wp.func
def _store_partial(g: NeighborGrid, k: int, acc: int):
    g.partial_i[k] = acc


def _make_combine(spec, grid, module):
    """Kernel that combines a particle's lane partials (in lane order: deterministic) and finishes."""
    acc_type = spec.acc_type
    data_type = spec.data_type
    targets = spec.targets
    finish = spec.finish
    use_min = spec.combine == "min"
    if acc_type is float:

        @wp.func
        def load(g: NeighborGrid, k: int) -> float:
            return g.partial_f[k]

    elif acc_type is wp.vec3:

        @wp.func
        def load(g: NeighborGrid, k: int) -> wp.vec3:
            return g.partial_v[k]

    else:

        @wp.func
        def load(g: NeighborGrid, k: int) -> int:
            return g.partial_i[k]

    @wp.func
    def combine(a: acc_type, b: acc_type) -> acc_type:
        if wp.static(use_min):
            return wp.min(a, b)
        return a + b

    @wp.kernel(module=module, name=f"{spec.name}_{grid}_combine".replace("-", "_"))
    def kernel(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, team: Team,
    ):
        tid = wp.tid()
        i = team.first + tid * team.stride
        if in_mask(kind[i], targets):
            lanes = g.particle_lanes
            acc = load(g, i * lanes)
            for lane in range(1, lanes):
                acc = combine(acc, load(g, i * lanes + lane))
            finish(c, d, i, x[i], acc)

    return kernel


def _make_kernel(spec, grid, search, module):
    process = _make_process(spec, grid)
    data_type = spec.data_type
    targets = spec.targets
    finish = spec.finish
    name = f"{spec.name}_{grid}_{search}".replace("-", "_")

    if search == "particle-loop":

        @wp.kernel(module=module, name=name)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, team: Team,
        ):
            # particle_lanes items per particle (consecutive threads on CUDA), each reading its
            # share of the stencil's rows into a partial sum that the combine kernel then
            # finishes: on a GPU, small scenes get enough threads to hide memory latency. One
            # lane: finish here.
            tid = wp.tid()
            t = team.first + tid * team.stride
            lanes = g.particle_lanes
            i = t
            if lanes > 1:
                i = t // lanes
            if in_mask(kind[i], targets):
                acc = process(g, x, kind, c, d, i, t - i * lanes, lanes)
                if lanes == 1:
                    finish(c, d, i, x[i], acc)
                else:
                    _store_partial(g, t, acc)

        return kernel

    elif search == "cell-loop":
        if grid != "dense":
            raise ValueError("the cell loop walks the cells of the dense grid: use grid = 'dense'")
        walls_are_targets = (int(targets) & ~int(MASK_FLUID)) != 0

        @wp.func
        def walk_cube(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, cell: int, t: int, part: int,
        ):
            o = part * g.part_stride
            k = g.bin_start[o + cell * g.x_bins] + t - cell * g.cell_lanes
            end = g.bin_start[o + (cell + 1) * g.x_bins]
            while k < end:
                i = slot_particle(g, k)
                if in_mask(kind[i], targets):
                    finish(c, d, i, x[i], process(g, x, kind, c, d, i, 0, 1))
                k += g.cell_lanes

        @wp.kernel(module=module, name=name)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, team: Team,
        ):
            # A group of cell_lanes threads per cube (one item on the CPU): the lanes take the
            # cube's particles in turn, and all of them read the same neighbour cubes, which on a
            # GPU the group's warp then shares through L1 instead of fetching them per particle.
            # The split layout's cubes hold fluid and static particles in two spans.
            tid = wp.tid()
            t = team.first + tid * team.stride
            cell = t // g.cell_lanes
            if g.static_pass == 0:
                walk_cube(g, x, kind, c, d, cell, t, 0)
            if wp.static(walls_are_targets):  # else the static span holds no target
                if g.split != 0:
                    walk_cube(g, x, kind, c, d, cell, t, 1)

        return kernel

    raise ValueError(f"unknown search {search!r}; expected one of {SEARCHES}")


# The staged cell loop (Solver.set_staged_cells; CUDA's other form of the cell loop): per number of
# dimensions, the threads of a block, the cubes of the x-row run it takes, and the candidates it
# stages per neighbour row. A cube of side 2.3 l0 holds ~5 particles in 2D and ~12 in 3D, and a
# row of cubes crosses 2 or 3 lattice lines per axis, so a staged row of (run + 2) cubes holds at
# most ~126 at rest in either case; more than the capacity, and the rest is read from global memory.
STAGE_BLOCK = {2: 128, 3: 64}
STAGE_RUN = {2: 16, 3: 4}
STAGE_CAPACITY = 128


def stage_runs(dims, dimension: int) -> int:
    """Runs of STAGE_RUN cubes along x over the grid of ``dims`` cells (each x-row: whole runs and
    a shorter last one)."""
    run = STAGE_RUN[dimension]
    return -(-int(dims[0]) // run) * int(dims[1]) * int(dims[2])


def _make_staged_kernel(spec, module, dimension, capacity):
    """Pass ``spec`` in the seed's cell loop, with the neighbour cubes staged in shared memory.

    The mapping (CUDA): a thread block takes a run of STAGE_RUN consecutive cubes of one x-row;
    their particles are contiguous in the sorted order, and so are, in each of the 3^(d-1)
    neighbouring x-rows (the row itself included), the particles of the cubes from one before
    the run to one after it: every candidate of every particle of the run lies in those
    3^(d-1) spans, for any reach up to one cube side (each pass's reach). The block first copies
    the first ``capacity`` positions of each span into shared memory (``wp.tile_load``, all its
    threads at once, coalesced), then its threads take the run's particles in turn, and each
    reads its own clipped stencil (``row_bins``, the same spans in the same order as the other
    loops) from the staged copy, and past the capacity from global memory. So the particles of
    one cube, and of its run, share one fetch of their neighbour cubes: the seed's point. The
    split layout's walls and dummies (their own spans, read by few particles) are not staged.

    The CPU device runs a block as one thread (``wp.block_dim()`` is 1 there), which then walks
    the whole run; Warp's CPU tiles share one buffer per process, so there it needs one solver
    thread (Solver.set_staged_cells).
    """
    init = spec.init
    start_parts = _make_parts(spec)
    finish = spec.finish
    targets = spec.targets
    data_type = spec.data_type
    acc_type = spec.acc_type
    visit_at = _make_visit_at(spec)
    pass_reach, static_reach = _make_reach(spec.reach)
    same_reach = spec.reach == "build"
    walls_are_targets = (int(targets) & ~int(MASK_FLUID)) != 0
    rows_n = 3 ** (dimension - 1)
    dz0 = 1 if dimension == 3 else 0  # the run's row among the staged rows across z
    cap = int(capacity)
    run = STAGE_RUN[dimension]

    @wp.func
    def visit_staged(
        g: NeighborGrid, c: Constants, d: data_type, x: wp.array[wp.vec3], kind: wp.array[wp.int32],
        i: int, xi: wp.vec3, span: wp.vec2i, stage: Any, base: int, start: int, acc: acc_type,
    ) -> acc_type:
        # slot k of the row's staged span sits at stage[base + k - start] up to the capacity
        k = span[0]
        while k < span[1]:
            j = slot_particle(g, k)  # (not in cell order: nothing staged is read)
            off = k - start
            xj = wp.vec3()
            if g.in_cell_order != 0 and off >= 0 and off < wp.static(cap):
                xj = stage[base + off]
            else:
                xj = load_position(x, j)
            acc = visit_at(c, d, kind, i, xi, j, xj, acc)
            k += 1
        return acc

    @wp.func
    def process_staged(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, i: int, stage: Any, xa: int, ky0: int, kz0: int,
    ) -> acc_type:
        # _make_process's dense body, one lane, with the run's spans read from the stage
        xi = x[i]
        acc = init(c, d, i)
        q = (xi - g.origin) * g.inv_cell
        rc = pass_reach(g, c) * g.inv_cell
        rs = static_reach(g, c) * g.inv_cell
        rows = stencil_rows(g, q, rc)
        first_part, parts, acc = start_parts(g, i, q, 0, acc)
        for kz in range(rows[2], rows[3] + 1):
            for ky in range(rows[0], rows[1] + 1):
                bins = row_bins(g, q, rc, ky, kz)
                if first_part == 0:
                    # A row beyond the staged ones (a reach a rounding above one cube side) reads
                    # global memory: start past every slot.
                    dy = ky - ky0
                    dz = kz - kz0
                    base = int(0)
                    start = int(-wp.static(cap) - 1)
                    if dy >= -1 and dy <= 1 and dz >= -wp.static(dz0) and dz <= wp.static(dz0):
                        base = ((dy + 1) + 3 * (dz + wp.static(dz0))) * wp.static(cap)
                        # the row's staged span starts at cube xa (as the kernel loaded it)
                        start = g.bin_start[((kz * g.dims[1] + ky) * g.dims[0] + xa) * g.x_bins]
                    span = part_span(g, 0, bins)
                    acc = visit_staged(g, c, d, x, kind, i, xi, span, stage, base, start, acc)
                if parts > 1:
                    if wp.static(not same_reach):
                        bins = row_bins(g, q, rs, ky, kz)
                    acc = visit_staged(g, c, d, x, kind, i, xi, part_span(g, 1, bins), stage, 0,
                                       -wp.static(cap) - 1, acc)
        return acc

    @wp.func
    def walk_run(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, part: int, first: int, end: int, lane: int, lanes: int, stage: Any,
        xa: int, ky0: int, kz0: int,
    ):
        o = part * g.part_stride
        k = g.bin_start[o + first * g.x_bins] + lane
        stop = g.bin_start[o + end * g.x_bins]
        while k < stop:
            i = slot_particle(g, k)
            if in_mask(kind[i], targets):
                finish(c, d, i, x[i], process_staged(g, x, kind, c, d, i, stage, xa, ky0, kz0))
            k += lanes

    # No grid-stride loop: a block takes one run. A block that looped would restage the next run
    # while its slower threads still read this one's stage (a shared tile's writes sync after,
    # not before).
    @wp.kernel(module=module, name=f"{spec.name}_dense_cell_loop_staged", grid_stride=False)
    def kernel(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, team: Team,
    ):
        t = team.first + wp.tid() * team.stride
        lanes = wp.block_dim()
        lane = t % lanes
        item = t // lanes
        runs_x = (g.dims[0] + wp.static(run) - 1) // wp.static(run)
        row = item // runs_x  # kz * dims_y + ky
        x0 = (item - row * runs_x) * wp.static(run)
        x1 = wp.min(x0 + wp.static(run), g.dims[0])
        ky0 = row % g.dims[1]
        kz0 = row // g.dims[1]
        xa = wp.max(x0 - 1, 0)
        first = row * g.dims[0] + x0
        end = row * g.dims[0] + x1
        # A run with no particle (most runs of the box above the fluid, once it has collapsed)
        # stages nothing. Every test below is the block's own, so its threads take the same
        # branches and all reach the cooperative loads, or none does.
        held = int(0)
        if g.static_pass == 0:
            held = g.bin_start[end * g.x_bins] - g.bin_start[first * g.x_bins]
        if wp.static(walls_are_targets):
            if g.split != 0:
                o = g.part_stride
                held += g.bin_start[o + end * g.x_bins] - g.bin_start[o + first * g.x_bins]
        if held == 0:
            return
        stage = wp.tile_empty(shape=(wp.static(rows_n * cap),), dtype=wp.vec3, storage="shared")
        for r in range(wp.static(rows_n)):
            ky = ky0 + r % 3 - 1
            kz = kz0 + r // 3 - wp.static(dz0)
            if ky >= 0 and ky < g.dims[1] and kz >= 0 and kz < g.dims[2]:  # else never read
                a = g.bin_start[((kz * g.dims[1] + ky) * g.dims[0] + xa) * g.x_bins]
                staged_row = wp.tile_load(x, shape=(wp.static(cap),), offset=(a,))
                wp.tile_assign(stage, staged_row, offset=(r * wp.static(cap),))
        if g.static_pass == 0:
            walk_run(g, x, kind, c, d, 0, first, end, lane, lanes, stage, xa, ky0, kz0)
        if wp.static(walls_are_targets):  # else the static span holds no target
            if g.split != 0:
                walk_run(g, x, kind, c, d, 1, first, end, lane, lanes, stage, xa, ky0, kz0)

    return kernel


def _pass_kernel(module, name, data_type, one, looped, max_registers=None):
    """The kernel of a pass over the lists: ``one(g, x, kind, c, d, i)`` (inlined) for item i.

    ``looped`` (the CPU device): the launch's one task per thread claims ranges of the items with
    the other threads' launches and loops over them (kernels/team.py). Otherwise (CUDA) a thread
    takes one item, with no loop: with one, the step at 2.68M particles took 2.64 against 2.39 ms
    on an NVIDIA H100.
    """
    if looped:

        @wp.kernel(module=module, name=name)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, team: Team,
        ):
            tid = wp.tid()
            lo, hi = team_next(team, tid, -1)
            while lo < hi:
                item = lo
                while item < hi:
                    one(g, x, kind, c, d, team.first + item * team.stride)
                    item += 1
                lo, hi = team_next(team, tid, hi)
            team_done(team, tid)

    else:

        @wp.kernel(module=module, name=name, cuda_max_registers=max_registers)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, team: Team,
        ):
            one(g, x, kind, c, d, team.first + wp.tid() * team.stride)

    return kernel


def _candidate_loader(data_type, padded):
    """How the passes over the lists and the recording pass load candidate j's position: from the
    data's padded copy (``padded``: CUDA's padded form, load_candidate, where the solver keeps
    the copies), or plainly from x (the CPU's looped form, and CUDA's plain one, its default)."""

    @wp.func(inline=True)
    def load_j(d: data_type, x: wp.array[wp.vec3], j: int) -> wp.vec3:
        if wp.static(padded):
            return load_candidate(d.x4, x, j)
        return load_position(x, j)

    return load_j


def _make_list_kernel(spec, module, looped, padded):
    """Pass ``spec`` over the neighbour lists that the density pass recorded.

    A list holds, in the grid loop's reading order, the fluid and wall j (LIST_KINDS: what every
    pass after density sums over; no dummies) within re + LIST_SKIN l0 of i at r*, where the
    grid was built, and the pass sums those of them its own test admits (within re and so on),
    as the grid loop does, without loading their kinds (but for the viscosity pass, below):
    - P_min and the gradient read r*: the j within re there are all listed;
    - the collision pass reads the corrected positions, each within the 0.2 l0 margin of r*, so
      its pairs, closer than the collision distance there, are within that + 0.4 l0 < re at r*;
    - the next step's viscosity pass reads the step's final positions: a pair within re there
      was within re + LIST_SKIN l0 at r* if neither particle moved more than LIST_SKIN l0 / 2
      since; a particle in a cell next to one that did (``flag_drift``, ``list_stale``) reads
      the grid instead.
    Either way the sums are the grid loop's, bit for bit (the same pairs, in the same order: a
    row's candidates in slot order, rows in turn, whatever the target's position). A particle
    whose list overflowed reads the grid.
    """
    if int(spec.sources) != int(LIST_KINDS):
        raise ValueError(f"the {spec.name} pass sums over other kinds than the lists hold")
    may_be_stale = spec.reach == "moved"  # at positions after the lists' r*: the next step's
    process = _make_process(spec, "dense")
    # The next step's viscosity pass still loads the kinds: between steps the checks
    # (Simulation.check) may retire a listed particle that left the box.
    visit_at = _make_visit_at(spec, check_kind=may_be_stale)
    unroll = LIST_UNROLL if not looped else 1
    init = spec.init
    finish = spec.finish
    targets = spec.targets
    data_type = spec.data_type
    load_j = _candidate_loader(data_type, padded)

    @wp.func(inline=True)
    def one(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, i: int,
    ):
        if in_mask(kind[i], targets):
            xi = x[i]
            count = g.list_count[i]
            if wp.static(may_be_stale):
                if g.list_stale[cell_index(cell_of(c, xi), c.grid_dims)] != 0:
                    count = g.list_capacity + 1  # the grid, for the particles near a fast one
            if count > g.list_capacity:
                finish(c, d, i, xi, process(g, x, kind, c, d, i, 0, 1))
            else:
                acc = init(c, d, i)
                at = i * g.list_stride_i
                sk = g.list_stride_k
                end = at + count * sk
                if wp.static(unroll == 4):
                    # four entries at a time, their loads first: the gathers overlap
                    while at + 3 * sk < end:
                        j0 = g.list_index[at]
                        j1 = g.list_index[at + sk]
                        j2 = g.list_index[at + 2 * sk]
                        j3 = g.list_index[at + 3 * sk]
                        x0 = load_j(d, x, j0)
                        x1 = load_j(d, x, j1)
                        x2 = load_j(d, x, j2)
                        x3 = load_j(d, x, j3)
                        acc = visit_at(c, d, kind, i, xi, j0, x0, acc)
                        acc = visit_at(c, d, kind, i, xi, j1, x1, acc)
                        acc = visit_at(c, d, kind, i, xi, j2, x2, acc)
                        acc = visit_at(c, d, kind, i, xi, j3, x3, acc)
                        at += 4 * sk
                if wp.static(unroll >= 2):
                    while at + sk < end:
                        j0 = g.list_index[at]
                        j1 = g.list_index[at + sk]
                        x0 = load_j(d, x, j0)
                        x1 = load_j(d, x, j1)
                        acc = visit_at(c, d, kind, i, xi, j0, x0, acc)
                        acc = visit_at(c, d, kind, i, xi, j1, x1, acc)
                        at += 2 * sk
                while at < end:
                    j = g.list_index[at]
                    acc = visit_at(c, d, kind, i, xi, j, load_j(d, x, j), acc)
                    at += sk
                finish(c, d, i, xi, acc)

    return _pass_kernel(module, f"{spec.name}_list", data_type, one, looped, LIST_MAX_REGISTERS)


def _make_record_kernel(spec, module, looped, padded):
    """Pass ``spec`` (density) over the grid, recording each fluid particle's neighbour list.

    A fluid particle sums exactly as the grid loop does (same test, same order) and lists every
    fluid and wall j within re + LIST_SKIN l0 (LIST_KINDS; coincident ones too, which may part
    by the next step; not the dummies, which only density sums), up to the capacity (its count
    is the true number: above capacity the passes that read the list read the grid). A wall runs
    the same loop without listing, and with ``wall_skip`` only when a cell of its 3^d holds fluid:
    the others, whose pressure no fluid particle can read, get the pass's initial value (density:
    n = 0, P = 0). Walls and fluid share one loop, not one each: in cell order a warp near a wall
    holds both, and two loops would run one after the other there.
    """
    pair, init, finish = spec.pair, spec.init, spec.finish
    targets, sources = spec.targets, spec.sources
    data_type = spec.data_type
    # The grid's spans hold no retired particle (binned past the last bin): every j is present.
    every_kind = int(sources) == int(MASK_PRESENT)
    load_j = _candidate_loader(data_type, padded)

    @wp.func
    def record_at(
        g: NeighborGrid, c: Constants, d: data_type, x: wp.array[wp.vec3], kind: wp.array[wp.int32],
        i: int, xi: wp.vec3, listed: bool, all_listable: bool, base: int, j: int, acc: float,
        count: int,
    ):
        # all_listable: j is from a span of fluid only (the split layout's fluid span), no kind to load
        if j != i:
            xij = load_j(d, x, j) - xi
            r2 = wp.dot(xij, xij)
            if r2 < c.list_reach2:
                source = True
                if wp.static(not every_kind):
                    source = in_mask(kind[j], sources)
                if source:
                    if listed:
                        if all_listable or in_mask(kind[j], LIST_KINDS):
                            if count < g.list_capacity:
                                g.list_index[base + count * g.list_stride_k] = j
                            count += 1
                    if r2 < c.re2 and r2 > c.coincident2:  # visit's test, then visit's pair
                        acc = pair(c, d, i, j, xij, r2, acc)
        return acc, count

    @wp.func
    def record_span(
        g: NeighborGrid, c: Constants, d: data_type, x: wp.array[wp.vec3], kind: wp.array[wp.int32],
        i: int, xi: wp.vec3, listed: bool, all_listable: bool, base: int, span: wp.vec2i, acc: float,
        count: int,
    ):
        j = span[0]
        while j < span[1]:  # (a range() loop also tests its step's sign every iteration)
            acc, count = record_at(g, c, d, x, kind, i, xi, listed, all_listable, base, j, acc, count)
            j += 1
        return acc, count

    @wp.func(inline=True)
    def one(
        g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
        d: data_type, i: int,
    ):
        ki = kind[i]
        if in_mask(ki, targets):
            xi = x[i]
            acc = init(c, d, i)
            listed = ki == FLUID
            q = (xi - g.origin) * g.inv_cell
            # at the build positions: the lists' reach (padded against the clip's rounding) for
            # both spans, and for walls too, which then read the same rows as the fluid in their
            # warp (a wall sums only the j within re of it)
            rc = (c.list_reach + BUILD_REACH_PAD * c.l0) * g.inv_cell
            rows = stencil_rows(g, q, rc)
            parts = 1 + g.split
            if not listed:
                if g.wall_skip != 0 and not fluid_near(g, xi):
                    rows = wp.vec4i(0, -1, 0, -1)  # no row: n = init
                elif g.split != 0:  # as process: the static part summed once, then the fluid
                    acc = acc + g.static_n[i]
                    parts = 1
            elif parts > 1:
                if not statics_near(g, q):
                    parts = 1
            base = i * g.list_stride_i
            count = int(0)
            fluid_span = g.split != 0  # the split layout's first span holds the fluid only
            for kz in range(rows[2], rows[3] + 1):
                for ky in range(rows[0], rows[1] + 1):
                    bins = row_bins(g, q, rc, ky, kz)
                    acc, count = record_span(g, c, d, x, kind, i, xi, listed, fluid_span, base,
                                             part_span(g, 0, bins), acc, count)
                    if parts > 1:
                        acc, count = record_span(g, c, d, x, kind, i, xi, listed, False, base,
                                                 part_span(g, 1, bins), acc, count)
            if listed:
                g.list_count[i] = count
            finish(c, d, i, xi, acc)

    return _pass_kernel(module, f"{spec.name}_record", data_type, one, looped, RECORD_MAX_REGISTERS)


_CACHE = {}


def staged_kernels(dimension: int, capacity: int = STAGE_CAPACITY) -> dict:
    """The staged cell loop's pass kernels (_make_staged_kernel), by pass name, in a module of
    their own per number of dimensions and capacity: only a solver that stages compiles them."""
    key = ("staged", int(dimension), int(capacity))
    if key not in _CACHE:
        if dimension not in STAGE_RUN or capacity < 1:
            raise ValueError(f"no staged cell loop for dimension {dimension} and capacity {capacity}")
        suffix = "" if capacity == STAGE_CAPACITY else f"_cap{capacity}"
        module = wp.get_module(f"mpswarp_dense_cell_loop_staged{dimension}d{suffix}")
        module.options.update(_MODULE_OPTIONS)
        # the block the solver launches on CUDA (Warp builds a module per block size, and this one
        # is what an ahead-of-time build, such as kernel_resources.py's, compiles)
        module.options["block_dim"] = STAGE_BLOCK[dimension]
        _CACHE[key] = {spec.name: _make_staged_kernel(spec, module, dimension, capacity) for spec in PASSES}
    return _CACHE[key]


def neighbor_kernels(grid: str, search: str, looped: bool = False, padded: bool = True) -> dict:
    """All neighbour-pass kernels of one configuration, by pass name, in one Warp module.

    ``looped``: the passes over the lists loop over claimed ranges (the CPU device's form, see
    _pass_kernel); the dense particle loop's module then has a name of its own, so that each
    device compiles only its own form. ``padded`` (the other form, CUDA's with the copies): the
    passes over the lists and the recording pass read candidates from the padded copies
    (Solver.set_padded_copies); without (``_plain``, a module of its own) from x itself. The
    looped form reads x."""
    lists = grid == "dense" and search == "particle-loop"
    looped = bool(looped) and lists
    padded = bool(padded) and lists and not looped
    key = (grid, search, looped, padded)
    if key not in _CACHE:
        form = "_looped" if looped else "_plain" if lists and not padded else ""
        module = wp.get_module(f"mpswarp_{grid}_{search}{form}".replace("-", "_"))
        module.options.update(_MODULE_OPTIONS)
        if lists and not looped:
            module.options["fuse_fp"] = LIST_MODULE_FUSE_FP
        kernels = {spec.name: _make_kernel(spec, grid, search, module) for spec in PASSES}
        if search == "particle-loop":
            for spec in PASSES:
                kernels[spec.name + ":combine"] = _make_combine(spec, grid, module)
        if grid == "dense" and search == "particle-loop":
            for spec in PASSES:
                if spec.records:
                    kernels[spec.name + ":list"] = _make_record_kernel(spec, module, looped, padded)
                elif spec.name in ("viscosity", "pmin", "gradient", "collision"):
                    kernels[spec.name + ":list"] = _make_list_kernel(spec, module, looped, padded)
        _CACHE[key] = kernels
    return _CACHE[key]
