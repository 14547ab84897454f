"""Model (static data built once from a scene) and State (what changes every step)."""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
import warp as wp

from .errors import SceneError
from .checks import check_choice, check_integer
from .kernels import grid as grid_kernels
from .kernels.common import COINCIDENT_FRACTION, GRADIENT_PMIN, GRADIENT_SYMMETRIC, LIST_SKIN, STATUS_SIZE, Constants
from .kernels.neighbors import NeighborGrid
from .kernels.team import solo_team
from .particles import DUMMY, FLUID, WALL, Particles, count_particles, generate_particles, lattice_constants
from .scene import SEARCHES, VELOCITY_COURANT_LIMIT, Scene

# Device bytes per particle: two states (x, u, n, p, kind, id), the step's scratch (x*, u*,
# corrected x, u, the prediction's x, u in the last step's slots; P_min, neighbour count, the
# walls' static number density), the model's kinds and the identity order, the sort's
# double-length keys and values and its places and flags, and the hash grid's arrays; the
# neighbour lists add 4 bytes per entry and a count.
BYTES_PER_PARTICLE = 2 * (12 + 12 + 4 + 4 + 4 + 4) + (6 * 12 + 4 + 4 + 4) + 4 + 4 + 16 + 8 + 16
# per bin of the sort (a slab of a row of a cell): the fluid's and the walls' starts, the count
BYTES_PER_CELL = 12
X_BINS = 4  # slabs per cell: 0.575 l0 wide for re = 2.1 l0
ROW_SPLIT = 2  # rows per cell across y and z on CUDA (benchmarks/gpu_step.py compares 1 and 2)


def lattice_sites_within(dimension: int, radius: float) -> int:
    """Sites of the unit square/cubic lattice at distance 0 < r < radius from a site."""
    k = int(math.ceil(radius))
    axis = np.arange(-k, k + 1)
    grid = np.stack(np.meshgrid(*[axis] * dimension), axis=-1).reshape(-1, dimension)
    r2 = (grid * grid).sum(axis=1)
    return int(np.count_nonzero((r2 > 0) & (r2 < radius * radius)))


def list_capacity(dimension: int, re_over_l0: float) -> int:
    """Entries a particle's neighbour list holds (Solver.set_neighbor_list): its neighbours within
    re + LIST_SKIN l0, room for 1.6x the lattice's count (12 in 2D, 32 in 3D for re = 2.1 l0),
    in whole 8s."""
    return 8 * math.ceil(1.6 * lattice_sites_within(dimension, re_over_l0 + LIST_SKIN) / 8)


# The largest index the kernels' 32-bit index arithmetic holds (Solver's arrays are refused past it).
KERNEL_INDEX_MAX = 2**31 - 1


def list_index_end(particles: int, capacity: int) -> int:
    """The largest index the passes' loops over the neighbour lists reach: a loop ends at
    i + count * n (slot-major) or i * capacity + count, one list beyond the last entry. The
    kernels' index arithmetic is 32-bit, so it must stay within KERNEL_INDEX_MAX
    (Solver.set_neighbor_list)."""
    return particles * (capacity + 1)


def check_particles(particles: Particles, dimension: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Given initial particles as (positions, velocities, kinds) arrays (float32, float32, int32),
    checked on the host before anything is built from them.

    Positions and velocities are (N, 3) and finite (z = 0 in 2D, the fluid's velocities too);
    kinds are N integers, each fluid, wall or dummy, the fluid first. Converted as the
    lattice's particles are, so that the checks change no value the model builds from.
    """
    if not isinstance(particles, Particles):
        raise TypeError(f"particles must be a Particles (positions, velocities, kinds), "
                        f"got {type(particles).__name__}")
    arrays = []
    for name in ("positions", "velocities"):
        where = f"particles.{name}"
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                a = np.array(getattr(particles, name), dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise TypeError(f"{where} must be an (N, 3) array of numbers: {e}") from None
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{where} must be an (N, 3) array (z = 0 in 2D), got shape {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if len(bad):
            raise ValueError(f"{where}: {len(bad)} row(s) not finite in float32 (first: particle {bad[0]}, "
                             f"{a[bad[0]].tolist()})")
        arrays.append(a)
    x, u = arrays
    if u.shape != x.shape:
        raise ValueError(f"particles.velocities must have the positions' shape {x.shape}, got {u.shape}")
    kinds = np.asarray(particles.kinds)
    if kinds.dtype == np.bool_ or not np.issubdtype(kinds.dtype, np.integer):
        raise TypeError(f"particles.kinds must be integers (0 fluid, 1 wall, 2 dummy), got dtype {kinds.dtype}")
    if kinds.shape != (len(x),):
        raise ValueError(f"particles.kinds must have shape ({len(x)},), one per position, got {kinds.shape}")
    bad = np.flatnonzero(~np.isin(kinds, (FLUID, WALL, DUMMY)))
    if len(bad):
        raise ValueError(f"particles.kinds must be 0 (fluid), 1 (wall) or 2 (dummy): particle {bad[0]} "
                         f"is {kinds[bad[0]]} ({len(bad)} such)")
    kinds = kinds.astype(np.int32)
    fluid = kinds == FLUID
    nf = int(np.count_nonzero(fluid))
    if nf == 0:
        raise ValueError("particles.kinds holds no fluid particle (kind 0)")
    if not fluid[:nf].all():
        static = int(np.argmin(fluid))
        later = static + int(np.argmax(fluid[static:]))
        raise ValueError(f"particles.kinds: the fluid must come first, but particle {later} is fluid and "
                         f"particle {static} before it a {'wall' if kinds[static] == WALL else 'dummy'}")
    if dimension == 2:
        for where, a in (("particles.positions", x), ("particles.velocities", u[:nf])):
            off = np.flatnonzero(a[:, 2] != 0.0)
            if len(off):
                raise ValueError(f"{where}: a 2D scene needs z = 0 (column 2), but particle {off[0]} has "
                                 f"z = {a[off[0], 2]:g} ({len(off)} such)")
    return x, u, kinds


def _free_memory(device: wp.context.Device) -> int:
    if device.is_cuda:
        return int(device.free_memory)
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):  # pragma: no cover - platforms without sysconf
        return 1 << 62


class State:
    """Time-varying particle arrays, made by :meth:`Model.state`.

    Attributes:
        particle_x: Positions [m], vec3 (z = 0 in 2D).
        particle_u: Velocities [m/s].
        particle_n: Number density n* of the last step [1].
        particle_p: Pressure of the last step [Pa]. With neighbour lists (the default), walls
            with no fluid particle in their 3^d cells at the last step's build are not summed
            (no fluid particle could reach them): n = 0, P = 0.
        particle_kind: Kind of each slot (0 fluid, 1 wall, 2 dummy, 3 retired).
        particle_id: The scene's index of the particle in each slot. The model lays the walls
            and dummies out in cell order and the dense grid keeps the fluid in cell order, so
            slots and ids differ.
    """

    ARRAYS = ("particle_x", "particle_u", "particle_n", "particle_p", "particle_kind", "particle_id")

    def __init__(self, model: Model):
        dev = model.device
        self.particle_x = wp.array(model.initial_x, dtype=wp.vec3, device=dev)
        self.particle_u = wp.array(model.initial_u, dtype=wp.vec3, device=dev)
        self.particle_n = wp.zeros(model.particle_count, dtype=float, device=dev)
        self.particle_p = wp.zeros(model.particle_count, dtype=float, device=dev)
        self.particle_kind = wp.array(model.initial_kind, dtype=wp.int32, device=dev)
        self.particle_id = wp.array(model.initial_id, dtype=wp.int32, device=dev)

    def assign(self, other: State) -> None:
        for name in self.ARRAYS:
            wp.copy(getattr(self, name), getattr(other, name))


class Model:
    """Everything about a scene that does not change during a run.

    Attributes:
        scene: The validated scene.
        device: The Warp device.
        dimension: 2 or 3.
        l0: Particle spacing [m].
        re: Effective radius [m].
        n0: Reference number density [1].
        lambda0: Laplacian coefficient [m^2].
        dt: Time step [s].
        sound_speed: Artificial sound speed c [m/s].
        particle_count, fluid_count: Particle numbers.
        initial_x, initial_u, initial_kind: The initial particles (numpy) in the model's slot
            layout: the fluid first, in the scene's order, then the walls and dummies in the dense
            grid's cell order (the order of their sort keys, stable), which the step keeps them in
            (the split layout, see ``Solver``). Walls and dummies start at rest.
        initial_id: The scene's index of the particle in each slot of that layout.
        static_keys: The sort keys of the walls and dummies, in that layout (ascending).
        particle_kind: Device array of the initial kinds, in that layout (diagnostics).
        box_lo, box_hi: The simulation box (tank, walls and headroom) [m], 3 components.
        cell_size: Neighbour cell side re + 0.2 l0 [m].
        grid_dims: Cells per axis (1 along z in 2D).
        x_bins: Slabs per cell along x in the dense grid's sort (1: whole cells, the seed's stencil).
        row_split: Rows per cell across y (and z in 3D) in the dense grid's sort (1: whole cells);
            its default depends on ``search`` (the scene's unless given): the cell loop walks
            whole cells.
        row_split_yz: The split across y and across z (1 along z in 2D).
        row_dims: Rows of the sort across y and z (``grid_dims`` times the split; 1 along z in 2D).
        row_count: Rows of the sort in all.
        bin_count: Bins of the sort: rows x cells along x x slabs.
        constants: The :class:`Constants` struct the kernels receive.

    Args:
        scene: The scene (validated here).
        device: Warp device; None is Warp's default.
        particles: Initial particles instead of the scene's lattice: positions and velocities
            (N, 3) (z = 0 in 2D), kinds 0 fluid, 1 wall, 2 dummy, the fluid first; checked here.
        x_bins: Slabs per cell along x, an integer >= 1 (default ``X_BINS``).
        row_split: Rows per cell across y (and z), an integer >= 1 (default ``ROW_SPLIT`` on CUDA
            with slabs, else 1).
        search: The neighbour loop the solver will run (one of ``SEARCHES``; default the scene's).

    Raises:
        TypeError, ValueError: An argument of the wrong type or value, named in the message.
        SceneError: A scene that cannot be built (no fluid, too large for the device).
    """

    def __init__(self, scene: Scene, device: str | wp.context.Device | None = None,
                 particles: Particles | None = None, x_bins: int | None = None, row_split: int | None = None,
                 search: str | None = None):
        scene.validate()
        # The arguments first, before anything is built from them.
        if x_bins is not None:
            x_bins = check_integer(x_bins, "x_bins", 1, default=f"{X_BINS}")
        if row_split is not None:
            row_split = check_integer(row_split, "row_split", 1, default="1 on the CPU, 2 on CUDA")
        if search is not None:
            check_choice(search, "search", SEARCHES)
        given = None if particles is None else check_particles(particles, scene.dimension)
        if scene.time_step_adaptation:
            # Here, not in validate(): listing or loading a scene is not running it.
            warnings.warn(scene.time_step_adaptation, stacklevel=2)
        self.scene = scene
        self.device = wp.get_device(device)
        d = self.dimension = scene.dimension
        l0 = self.l0 = scene.l0
        self.re = scene.re
        n0, lam = lattice_constants(d, scene.numerics.re_over_l0)
        self.n0, self.lambda0 = n0, lam * l0 * l0
        self.dt = scene.time_step
        self.sound_speed = scene.sound_speed

        layers = scene.tank.wall_layers + scene.dummy_layers
        lo = np.zeros(3)
        hi = np.zeros(3)
        for a in range(d):
            lo[a] = scene.tank.min[a] - layers * l0
            hi[a] = scene.tank.max[a] + (scene.tank.headroom if a == 1 else layers * l0)
        if d == 2:
            lo[2], hi[2] = -l0, l0
        self.box_lo, self.box_hi = lo, hi
        self.cell_size = self.re + VELOCITY_COURANT_LIMIT * l0
        dims = [max(1, math.ceil((hi[a] - lo[a]) / self.cell_size)) for a in range(3)]
        if d == 2:
            dims[2] = 1
        self.grid_origin = lo.copy()
        if d == 2:
            self.grid_origin[2] = -0.5 * self.cell_size
        self.grid_dims = dims
        self.cell_count = math.prod(dims)
        # Slabs per cell along x in the sort key: the passes then read, of each row of cells,
        # only the slabs within reach (kernels/neighbors.py). 1 keeps whole cells (the seed's).
        self.x_bins = X_BINS if x_bins is None else x_bins
        # Rows per cell across y (and z) in the sort key: with 2 a pass reads the stencil as rows of
        # half cells, each clipped to reach, which leaves out more of the cells' far corners (175 ->
        # 113 candidates on the 3D lattice, 31 -> 25 in 2D) for 2.6x the rows: CUDA's default (on
        # an H100 the step is 14 % faster at 1.6M fluid). 1 keeps rows of whole cells: the CPU's
        # default, where the per-row cost outweighs the candidates saved.
        if row_split is None:
            whole = self.x_bins == 1 or (search or scene.numerics.search) == "cell-loop" or not self.device.is_cuda
            row_split = 1 if whole else ROW_SPLIT
        self.row_split = row_split
        self.row_split_yz = (self.row_split, self.row_split if d == 3 else 1)
        self.row_dims = [dims[1] * self.row_split_yz[0], dims[2] * self.row_split_yz[1]]
        self.row_count = self.row_dims[0] * self.row_dims[1]
        self.bin_cells = dims[0] * self.row_count
        self.bin_count = self.bin_cells * self.x_bins
        self.list_capacity = list_capacity(d, self.re / l0)

        if given is None:
            counts = count_particles(scene)
            self._check_capacity(counts.total, counts.fluid)
            particles = generate_particles(scene)
            kinds = np.asarray(particles.kinds, dtype=np.int32)
            x = np.asarray(particles.positions, dtype=np.float32)
            u = np.array(particles.velocities, dtype=np.float32)
        else:
            x, u, kinds = given
        nf = int(np.count_nonzero(kinds == FLUID))
        if given is not None:
            self._check_capacity(len(kinds), nf)
        self.particle_count = len(kinds)
        self.fluid_count = nf
        self.constants = self._constants()
        u[nf:] = 0.0
        order, self.static_keys = self._static_order(x, kinds)
        self.initial_id = order
        self.initial_x = x[order]
        self.initial_u = u[order]
        self.initial_kind = kinds[order]
        self.particle_kind = wp.array(self.initial_kind, dtype=wp.int32, device=self.device)

    def grid_struct(self) -> NeighborGrid:
        """The dense grid's geometry as the kernels see it (the Solver fills in the rest)."""
        g = NeighborGrid()
        g.query_radius = self.cell_size
        g.origin = wp.vec3(*self.grid_origin)
        g.inv_cell = 1.0 / self.cell_size
        g.dims = wp.vec3i(*self.grid_dims)
        g.x_bins = self.x_bins
        g.row_dims = wp.vec2i(*self.row_dims)
        g.row_scale = wp.vec2(*[float(k) for k in self.row_split_yz])
        g.row_width = wp.vec2(*[1.0 / k for k in self.row_split_yz])
        g.clip = 1 if self.x_bins > 1 else 0
        g.fluid_count = self.fluid_count
        g.part_stride = self.bin_count + 1
        return g

    def _static_order(self, x: np.ndarray, kinds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The slot layout (fluid in the scene's order, then walls and dummies by sort key) and
        the walls' and dummies' keys in it, from the step's own binning kernel on this device
        (so a particle on a slab's edge falls where the step's float32 arithmetic puts it)."""
        n, nf, dev = len(kinds), self.fluid_count, self.device
        keys = wp.zeros(n, dtype=wp.int32, device=dev)
        xd = wp.array(x, dtype=wp.vec3, device=dev)
        wp.launch(grid_kernels.bin_particles, dim=n, device=dev,
                  inputs=[xd, xd, self.constants, self.grid_struct(),
                          self.bin_count, wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=dev),
                          solo_team(n)],
                  outputs=[wp.array(kinds, dtype=wp.int32, device=dev), keys,
                           wp.zeros(n, dtype=wp.int32, device=dev), wp.zeros(STATUS_SIZE, dtype=wp.int32, device=dev)])
        static = keys.numpy()[nf:]
        rank = np.argsort(static, kind="stable")
        return np.concatenate([np.arange(nf), nf + rank]).astype(np.int32), static[rank]

    def static_bin_start(self) -> np.ndarray:
        """First slot of each bin among the walls and dummies (slots fluid_count.. in the layout),
        and the end (particle_count) last."""
        return (self.fluid_count + np.searchsorted(self.static_keys, np.arange(self.bin_count + 1))).astype(np.int32)

    def static_near_cells(self) -> np.ndarray:
        """1 for each cell (x fastest) with a wall or dummy in its 3^d cells, else 0."""
        bins_x = self.grid_dims[0] * self.x_bins
        row, bx = np.divmod(self.static_keys.astype(np.int64), bins_x)
        rz, ry = np.divmod(row, self.row_dims[0])
        nx, ny, nz = self.grid_dims
        occupied = np.zeros((nz + 2, ny + 2, nx + 2), dtype=bool)
        occupied[rz // self.row_split_yz[1] + 1, ry // self.row_split_yz[0] + 1, bx // self.x_bins + 1] = True
        near = np.zeros((nz, ny, nx), dtype=bool)
        for dz in range(3):
            for dy in range(3):
                for dx in range(3):
                    near |= occupied[dz: dz + nz, dy: dy + ny, dx: dx + nx]
        return near.ravel().astype(np.int32)

    def _check_capacity(self, total: int, fluid: int) -> None:
        if fluid == 0:
            raise SceneError("fluid", "the fluid blocks hold no lattice site (smaller than l0?)")
        # the field to blame: the walls' and dummies' layers where they hold most of the particles
        where = "particle_spacing" if 2 * fluid >= total else "tank.wall_layers / tank.dummy_layers"
        if total >= 2**30:
            raise SceneError(where, f"{total:,} particles ({fluid:,} fluid) exceed the int32 index range of "
                                    f"the grid sort")
        if self.bin_count >= 2**31 - 1:
            raise SceneError("particle_spacing",
                             f"{self.bin_count:,} bins of the grid sort exceed the int32 key range")
        need = total * (BYTES_PER_PARTICLE + 4 * (self.list_capacity + 1)) + (self.bin_count + 1) * BYTES_PER_CELL
        have = _free_memory(self.device)
        if need > have:
            raise SceneError(where,
                             f"{total:,} particles ({fluid:,} fluid) and {self.cell_count:,} cells need "
                             f"{need / 2**30:.2f} GiB; "
                             f"device {self.device.alias} has {have / 2**30:.2f} GiB free")

    def _constants(self) -> Constants:
        s, p = self.scene, self.scene.physics
        c = Constants()
        c.dim = self.dimension
        c.l0 = self.l0
        c.re = self.re
        c.re2 = self.re * self.re
        c.n0 = self.n0
        c.inv_n0 = 1.0 / self.n0
        c.lambda0 = self.lambda0
        c.coincident2 = (COINCIDENT_FRACTION * self.l0) ** 2
        c.r_cap = s.numerics.weight_cap_over_l0 * self.l0
        c.r_cap2 = c.r_cap * c.r_cap
        c.inv_r_cap = 1.0 / c.r_cap if c.r_cap > 0.0 else float(np.finfo(np.float32).max)
        c.rho = p.density
        c.inv_rho = 1.0 / p.density
        c.pressure_coeff = self.sound_speed**2 * p.density / self.n0
        c.nu = s.effective_viscosity  # physical plus artificial (alpha c l0)
        c.laplacian_coeff = 2.0 * self.dimension / (self.lambda0 * self.n0)
        c.gradient_coeff = self.dimension / self.n0
        g = np.zeros(3)
        g[: self.dimension] = p.gravity
        c.gravity = wp.vec3(*g)
        c.gradient_form = GRADIENT_PMIN if p.pressure_gradient == "pmin" else GRADIENT_SYMMETRIC
        c.collision2 = (p.collision_distance_over_l0 * self.l0) ** 2
        c.collision_reach = (p.collision_distance_over_l0 + VELOCITY_COURANT_LIMIT) * self.l0
        c.restitution = p.restitution
        c.margin2 = (VELOCITY_COURANT_LIMIT * self.l0) ** 2
        c.list_reach = self.re + LIST_SKIN * self.l0
        c.list_reach2 = c.list_reach * c.list_reach
        c.list_drift2 = (0.5 * LIST_SKIN * self.l0) ** 2
        c.box_lo = wp.vec3(*self.box_lo)
        c.box_hi = wp.vec3(*self.box_hi)
        c.grid_origin = wp.vec3(*self.grid_origin)
        c.grid_inv_cell = 1.0 / self.cell_size
        c.grid_dims = wp.vec3i(*self.grid_dims)
        return c

    def state(self) -> State:
        """A new State at the scene's initial condition."""
        return State(self)
