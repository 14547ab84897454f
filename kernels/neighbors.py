"""Neighbour iteration: how particle i finds the j that a pass sums over.

The physics passes (:mod:`mpswarp.kernels.passes`) are combined here with one of three
neighbour sources and one of two loop orders:

- ``all-pairs``: every particle j (O(N^2)), the seed's "no search";
- ``dense``: a cell grid of side re + 0.2 l0 covering the simulation box, particles sorted by
  cell; the cells of one x-row are contiguous in the sorted order, so the 3^d stencil is read as
  3^(d-1) contiguous ranges;
- ``hash``: Warp's ``wp.HashGrid`` with the same cell side.

Loop orders: ``particle-loop`` (the textbook's: one thread per particle, which finds its cube and
loops over the neighbouring cubes) and ``cell-loop`` (the seed's proposal: for each cube, for each
particle in it, the neighbouring cubes; on the CPU device one kernel thread walks one cube's
particles, so they share the same neighbour cubes while they are hot in cache).

All kernels of one (grid, search) configuration are built into one Warp module, so a
configuration costs one compilation however many passes it has.
"""

import warp as wp

from . import passes
from .common import (
    MASK_FLUID,
    MASK_FLUID_WALL,
    MASK_PRESENT,
    Constants,
    in_mask,
)

GRIDS = ("dense", "hash", "all-pairs")
SEARCHES = ("particle-loop", "cell-loop")

_MODULE_OPTIONS = {"enable_backward": False}


@wp.struct
class NeighborGrid:
    """Either neighbour structure, as the kernels see it (unused fields stay empty)."""

    hash_id: wp.uint64
    query_radius: float
    cell_start: wp.array[wp.int32]  # first sorted slot of each cell; cell_start[cells] = end
    sorted_index: wp.array[wp.int32]  # particle index at each sorted slot
    origin: wp.vec3
    inv_cell: float
    dims: wp.vec3i
    cell_lanes: int  # threads per cube in the cell loop


class PassSpec:
    """One neighbour pass: its data struct, accumulator type, funcs and particle masks."""

    def __init__(self, name, data_type, acc_type, init, pair, finish, targets, sources, short_range=False):
        self.name = name
        # A short-range pass (the collision model) only needs neighbours within the collision
        # distance: the cells it reads are those within that distance plus the margin, mostly
        # 2 per axis instead of 3.
        self.short_range = short_range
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
             passes.density_pair, passes.density_finish, MASK_FLUID_WALL, MASK_PRESENT),
    PassSpec("pmin", passes.PminData, float, passes.pmin_init,
             passes.pmin_pair, passes.pmin_finish, MASK_FLUID, MASK_FLUID_WALL),
    # seed eq. 10 + eq. 11
    PassSpec("gradient", passes.GradientData, wp.vec3, passes.gradient_init,
             passes.gradient_pair, passes.gradient_finish, MASK_FLUID, MASK_FLUID_WALL),
    PassSpec("collision", passes.CollisionData, wp.vec3, passes.collision_init,
             passes.collision_pair, passes.collision_finish, MASK_FLUID, MASK_FLUID_WALL, short_range=True),
    PassSpec("count", passes.CountData, int, passes.count_init,
             passes.count_pair, passes.count_finish, MASK_PRESENT, MASK_PRESENT),
)


def _make_visit(spec):
    pair = spec.pair
    data_type = spec.data_type
    acc_type = spec.acc_type
    sources = spec.sources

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
        if j != i:
            xij = x[j] - xi
            r2 = wp.dot(xij, xij)
            # Distance first: most candidates of the 3^d stencil lie beyond re, and their kind
            # need not be loaded at all.
            if r2 < c.re2 and r2 > c.coincident2:
                if in_mask(kind[j], sources):
                    return pair(c, d, i, j, xij, r2, acc)
        return acc

    return visit


def _make_reach(short_range):
    """How far from i the pass looks for neighbours' build positions [m]."""

    @wp.func
    def pass_reach(g: NeighborGrid, c: Constants) -> float:
        if wp.static(short_range):
            return c.collision_reach
        return g.query_radius

    return pass_reach


def _make_process(spec, grid):
    """The per-particle body of a pass: gather over i's neighbours, then finish."""
    visit = _make_visit(spec)
    pass_reach = _make_reach(spec.short_range)
    init = spec.init
    finish = spec.finish
    data_type = spec.data_type

    if grid == "dense":

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int,
        ):
            xi = x[i]
            acc = init(c, d, i)
            # The cells within reach of i's current position; only j's drift since the build
            # needs the margin, so reach = re + 0.2 l0 is one cell side: 3 cells per axis.
            reach = pass_reach(g, c)
            lo = (xi - wp.vec3(reach) - g.origin) * g.inv_cell
            hi = (xi + wp.vec3(reach) - g.origin) * g.inv_cell
            x0 = wp.max(int(wp.floor(lo[0])), 0)
            x1 = wp.min(int(wp.floor(hi[0])), g.dims[0] - 1)
            y0 = wp.max(int(wp.floor(lo[1])), 0)
            y1 = wp.min(int(wp.floor(hi[1])), g.dims[1] - 1)
            z0 = wp.max(int(wp.floor(lo[2])), 0)
            z1 = wp.min(int(wp.floor(hi[2])), g.dims[2] - 1)
            if x0 <= x1:
                for kz in range(z0, z1 + 1):
                    for ky in range(y0, y1 + 1):
                        row = (kz * g.dims[1] + ky) * g.dims[0]
                        for k in range(g.cell_start[row + x0], g.cell_start[row + x1 + 1]):
                            acc = visit(c, d, x, kind, i, xi, g.sorted_index[k], acc)
            finish(c, d, i, xi, acc)

    elif grid == "hash":

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int,
        ):
            xi = x[i]
            acc = init(c, d, i)
            query = wp.hash_grid_query(g.hash_id, xi, pass_reach(g, c))
            j = int(0)
            while wp.hash_grid_query_next(query, j):
                acc = visit(c, d, x, kind, i, xi, j, acc)
            finish(c, d, i, xi, acc)

    elif grid == "all-pairs":

        @wp.func
        def process(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type, i: int,
        ):
            xi = x[i]
            acc = init(c, d, i)
            for j in range(x.shape[0]):
                acc = visit(c, d, x, kind, i, xi, j, acc)
            finish(c, d, i, xi, acc)

    else:
        raise ValueError(f"unknown grid {grid!r}; expected one of {GRIDS}")
    return process


def _make_kernel(spec, grid, search, module):
    process = _make_process(spec, grid)
    data_type = spec.data_type
    targets = spec.targets
    name = f"{spec.name}_{grid}_{search}".replace("-", "_")

    if search == "particle-loop":

        @wp.kernel(module=module, name=name)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type,
        ):
            i = wp.tid()
            if in_mask(kind[i], targets):
                process(g, x, kind, c, d, i)

    elif search == "cell-loop":
        if grid != "dense":
            raise ValueError("the cell loop walks the cells of the dense grid: use grid = 'dense'")

        @wp.kernel(module=module, name=name)
        def kernel(
            g: NeighborGrid, x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants,
            d: data_type,
        ):
            # A group of cell_lanes threads per cube (one thread on the CPU): the lanes take the
            # cube's particles in turn, and all of them read the same neighbour cubes, which on a
            # GPU the group's warp then shares through L1 instead of fetching them per particle.
            t = wp.tid()
            cell = t // g.cell_lanes
            k = g.cell_start[cell] + t - cell * g.cell_lanes
            end = g.cell_start[cell + 1]
            while k < end:
                i = g.sorted_index[k]
                if in_mask(kind[i], targets):
                    process(g, x, kind, c, d, i)
                k += g.cell_lanes

    else:
        raise ValueError(f"unknown search {search!r}; expected one of {SEARCHES}")
    return kernel


_CACHE = {}


def neighbor_kernels(grid: str, search: str) -> dict:
    """All neighbour-pass kernels of one configuration, by pass name, in one Warp module."""
    key = (grid, search)
    if key not in _CACHE:
        module = wp.get_module(f"mpswarp_{grid}_{search}".replace("-", "_"))
        module.options.update(_MODULE_OPTIONS)
        _CACHE[key] = {spec.name: _make_kernel(spec, grid, search, module) for spec in PASSES}
    return _CACHE[key]
