"""Per-step grid build and checks: bin particles into cells, catch escaped and NaN particles."""

import warp as wp

from .common import (
    FLUID,
    RETIRED,
    STATUS_ESCAPED_COUNT,
    STATUS_ESCAPED_PARTICLE,
    STATUS_ESCAPED_STEP,
    STATUS_NAN_COUNT,
    STATUS_NAN_PARTICLE,
    STATUS_NAN_STEP,
    STATUS_STEP,
    Constants,
)
from .neighbors import NeighborGrid

wp.set_module_options({"enable_backward": False})


@wp.kernel
def bin_particles(
    x: wp.array[wp.vec3],
    c: Constants,
    g: NeighborGrid,
    sentinel: int,
    kind: wp.array[wp.int32],
    cell_key: wp.array[wp.int32],
    sorted_index: wp.array[wp.int32],
    status: wp.array[wp.int32],
):
    """Check each fluid particle (NaN, outside the box), retire it if so, and key it by cell."""
    i = wp.tid()
    k = kind[i]
    xi = x[i]
    if k == FLUID:
        finite = wp.isfinite(xi)
        inside = (
            xi[0] >= c.box_lo[0] and xi[0] <= c.box_hi[0]
            and xi[1] >= c.box_lo[1] and xi[1] <= c.box_hi[1]
            and xi[2] >= c.box_lo[2] and xi[2] <= c.box_hi[2]
        )
        if not finite:
            wp.atomic_add(status, STATUS_NAN_COUNT, 1)
            wp.atomic_min(status, STATUS_NAN_PARTICLE, i)
            wp.atomic_min(status, STATUS_NAN_STEP, status[STATUS_STEP])
        elif not inside:
            wp.atomic_add(status, STATUS_ESCAPED_COUNT, 1)
            wp.atomic_min(status, STATUS_ESCAPED_PARTICLE, i)
            wp.atomic_min(status, STATUS_ESCAPED_STEP, status[STATUS_STEP])
        if not (finite and inside):
            # Out of every neighbour sum from now on; the host decides whether that is an error.
            kind[i] = RETIRED
            k = RETIRED
    key = sentinel
    if k != RETIRED:
        q = (xi - g.origin) * g.inv_cell
        cx = wp.clamp(int(wp.floor(q[0])), 0, g.dims[0] - 1)
        cy = wp.clamp(int(wp.floor(q[1])), 0, g.dims[1] - 1)
        cz = wp.clamp(int(wp.floor(q[2])), 0, g.dims[2] - 1)
        key = (cz * g.dims[1] + cy) * g.dims[0] + cx
    cell_key[i] = key
    sorted_index[i] = i


@wp.kernel
def cell_bounds(
    cell_key: wp.array[wp.int32],
    count: int,
    cells: int,
    cell_start: wp.array[wp.int32],
):
    """cell_start[c] = first sorted slot whose key is >= c, for c in [0, cells] (a lower bound)."""
    k = wp.tid()  # 0 .. count inclusive
    prev = int(-1)
    if k > 0:
        prev = cell_key[k - 1]
    cur = cells
    if k < count:
        cur = wp.min(cell_key[k], cells)
    for cell in range(prev + 1, cur + 1):
        cell_start[cell] = k


@wp.kernel
def advance_step_counter(status: wp.array[wp.int32]):
    """Count steps on the device, so flags raised inside a captured graph know their step."""
    status[STATUS_STEP] = status[STATUS_STEP] + 1
