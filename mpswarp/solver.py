"""The explicit MPS step (METHOD.md, seed eqs. 5-11) as a recipe of kernel launches."""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import grid as grid_kernels
from .kernels import integrate
from .kernels.common import STATUS_SIZE
from .kernels.neighbors import NeighborGrid, neighbor_kernels
from .kernels.passes import (
    CollisionData,
    CountData,
    DensityData,
    GradientData,
    PminData,
    PredictData,
)
from .model import Model, State

_INT_MAX = np.iinfo(np.int32).max
# Slots that record the first offending particle and step start at INT_MAX (atomic_min).
_STATUS_INIT = np.array([0, _INT_MAX, _INT_MAX, 0, _INT_MAX, _INT_MAX, 0, _INT_MAX, _INT_MAX, 0],
                        dtype=np.int32)
assert len(_STATUS_INIT) == STATUS_SIZE


class Solver:
    """Explicit MPS with a neighbour grid built once per step.

    Args:
        model: The scene's model.
        grid: ``"dense"`` or ``"hash"``; defaults to the scene's.
        search: ``"particle-loop"``, ``"cell-loop"`` or ``"all-pairs"``; defaults to the scene's.

    Everything is allocated here, nothing in :meth:`step`, so that a step can be captured in a
    CUDA graph.
    """

    def __init__(self, model: Model, grid: str | None = None, search: str | None = None):
        self.model = model
        num = model.scene.numerics
        self.grid = grid or num.grid
        self.search = search or num.search
        if self.grid not in ("dense", "hash"):
            raise ValueError(f"grid must be 'dense' or 'hash', got {self.grid!r}")
        if self.search == "cell-loop" and self.grid != "dense":
            raise ValueError("the cell loop walks the cells of the dense grid: use grid='dense'")
        source = "all-pairs" if self.search == "all-pairs" else self.grid
        loop = "cell-loop" if self.search == "cell-loop" else "particle-loop"
        self.kernels = neighbor_kernels(source, loop)
        phys = model.scene.physics
        self.viscous = model.scene.effective_viscosity > 0.0  # physical or artificial
        self.pmin = phys.pressure_gradient == "pmin"
        self.collision = phys.collision_distance_over_l0 > 0.0

        dev = model.device
        n = model.particle_count
        self.x_star = wp.array(model.initial_x, dtype=wp.vec3, device=dev)
        self.u_star = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.x_corr = wp.array(model.initial_x, dtype=wp.vec3, device=dev)
        self.u_corr = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.p_min = wp.zeros(n if self.pmin else 1, dtype=float, device=dev)
        self.neighbor_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self.cell_key = wp.zeros(2 * n, dtype=wp.int32, device=dev)
        self.sorted_index = wp.zeros(2 * n, dtype=wp.int32, device=dev)
        self.cell_start = wp.zeros(model.cell_count + 1, dtype=wp.int32, device=dev)
        self.status = wp.array(_STATUS_INIT, dtype=wp.int32, device=dev)
        self.identity = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=dev)
        # The dense grid sorts the particles into cell order every step (coalesced neighbour reads).
        self.reorder = self.grid == "dense" and self.search != "all-pairs"
        self.x_sorted = wp.zeros(n if self.reorder else 1, dtype=wp.vec3, device=dev)
        self.u_sorted = wp.zeros(n if self.reorder else 1, dtype=wp.vec3, device=dev)

        g = NeighborGrid()
        g.query_radius = model.cell_size
        g.cell_start = self.cell_start
        g.sorted_index = self.sorted_index
        g.origin = wp.vec3(*model.grid_origin)
        g.inv_cell = 1.0 / model.cell_size
        g.dims = wp.vec3i(*model.grid_dims)
        # Cell loop: one thread per cube on the CPU; on a GPU a group of lanes per cube, about as
        # many as a cube holds particles (cube side 2.3 l0: ~5 in 2D, ~12 in 3D).
        g.cell_lanes = 1 if not dev.is_cuda else (8 if model.dimension == 2 else 16)
        self.hash_grid = None
        if self.grid == "hash" and self.search != "all-pairs":
            dims = model.grid_dims
            self.hash_grid = wp.HashGrid(dims[0], dims[1], dims[2], device=dev)
            self.hash_grid.reserve(n)
            g.hash_id = self.hash_grid.id
        self.neighbor_grid = g

    # -- the step ------------------------------------------------------------------------
    def step(self, state_in: State, state_out: State, dt: float) -> None:
        """Advance state_in by dt into state_out (METHOD.md, "One time step")."""
        m = self.model
        x_corr, u_corr = (self.x_corr, self.u_corr) if self.collision else (state_out.particle_x, state_out.particle_u)
        # Cubes of side re + 0.2 l0, built once per step; with the dense grid the particles are
        # also gathered into cell order, so that neighbours are contiguous in memory.
        self.build_grid(state_in.particle_x, state_in.particle_kind, state_in.particle_id)
        kind, ids = state_out.particle_kind, state_out.particle_id
        if self.reorder:
            x, u = self.x_sorted, self.u_sorted
            wp.launch(grid_kernels.permute_to_cells, dim=m.particle_count, device=m.device,
                      inputs=[self.sorted_index, state_in.particle_x, state_in.particle_u,
                              state_in.particle_kind, state_in.particle_id],
                      outputs=[x, u, kind, ids, self.x_star, x_corr, state_out.particle_x,
                               self.u_star, u_corr, state_out.particle_u])
        else:
            x, u = state_in.particle_x, state_in.particle_u
            wp.copy(kind, state_in.particle_kind)
            wp.copy(ids, state_in.particle_id)

        predict = PredictData()
        predict.u, predict.ids, predict.x_star, predict.u_star = u, ids, self.x_star, self.u_star
        predict.status, predict.dt = self.status, dt
        if self.viscous:
            self.gather("viscosity", x, predict, kind)  # eqs. 7 and 6
        else:
            wp.launch(integrate.predict, dim=m.particle_count, device=m.device,  # eq. 6, nu = 0
                      inputs=[x, kind, m.constants, predict])
        density = DensityData()
        density.n, density.p = state_out.particle_n, state_out.particle_p
        self.gather("density", self.x_star, density, kind)  # eqs. 9 and 8
        if self.pmin:
            pmin = PminData()
            pmin.p, pmin.p_min = state_out.particle_p, self.p_min
            self.gather("pmin", self.x_star, pmin, kind)
        grad = GradientData()
        grad.p, grad.p_min, grad.u_star = state_out.particle_p, self.p_min, self.u_star
        grad.x_ref, grad.ids, grad.x_out, grad.u_out = x, ids, x_corr, u_corr
        grad.status, grad.dt = self.status, dt
        self.gather("gradient", self.x_star, grad, kind)  # eqs. 10 and 11
        if self.collision:
            col = CollisionData()
            col.kind, col.u = kind, u_corr
            col.x_out, col.u_out, col.dt = state_out.particle_x, state_out.particle_u, dt
            self.gather("collision", x_corr, col, kind)  # METHOD.md step 6
        wp.launch(grid_kernels.advance_step_counter, dim=1, inputs=[self.status], device=m.device)

    def build_grid(self, x: wp.array, kind: wp.array | None = None, ids: wp.array | None = None) -> None:
        """Check and bin the particles, then build the neighbour structure on the device.

        Leaves ``sorted_index`` holding the cell order of the slots (dense grid); the step then
        gathers the particles into that order.
        """
        m = self.model
        n = m.particle_count
        kind = m.particle_kind if kind is None else kind
        ids = self.identity if ids is None else ids
        wp.launch(grid_kernels.bin_particles, dim=n, device=m.device,
                  inputs=[x, m.constants, self.neighbor_grid, m.cell_count, ids],
                  outputs=[kind, self.cell_key, self.sorted_index, self.status])
        if self.search == "all-pairs":
            return
        if self.grid == "dense":
            wp.utils.radix_sort_pairs(self.cell_key, self.sorted_index, n)
            wp.launch(grid_kernels.cell_bounds, dim=m.cell_count + 1, device=m.device,
                      inputs=[self.cell_key, n], outputs=[self.cell_start])
        else:
            self.hash_grid.build(x, m.cell_size)

    def gather(self, name: str, x: wp.array, data, kind: wp.array | None = None) -> None:
        """Launch neighbour pass ``name`` over positions x (a grid for x must have been built)."""
        m = self.model
        kind = m.particle_kind if kind is None else kind
        dim = m.cell_count * self.neighbor_grid.cell_lanes if self.search == "cell-loop" else m.particle_count
        wp.launch(self.kernels[name], dim=dim, device=m.device,
                  inputs=[self.neighbor_grid, x, kind, m.constants, data])

    # -- diagnostics ---------------------------------------------------------------------
    def count_neighbors(self, x: wp.array) -> np.ndarray:
        """Neighbours within re of every particle (dummies included), with a fresh grid.

        x is in the scene's particle order, with the model's initial kinds.
        """
        self.build_grid(x)
        data = CountData()
        data.count = self.neighbor_count
        self.gather("count", x, data)
        return self.neighbor_count.numpy()

    def read_status(self) -> np.ndarray:
        """The device's check counters (one host synchronisation)."""
        return self.status.numpy()

    def clear_flags(self) -> None:
        """Reset the check counters, keeping the device step counter."""
        status = self.status.numpy()
        init = _STATUS_INIT.copy()
        init[-1] = status[-1]
        self.status.assign(init)

    def check_positions(self, state: State) -> None:
        """Run the escape and NaN checks on positions that no step has binned yet."""
        m = self.model
        wp.launch(grid_kernels.bin_particles, dim=m.particle_count, device=m.device,
                  inputs=[state.particle_x, m.constants, self.neighbor_grid, m.cell_count, state.particle_id],
                  outputs=[state.particle_kind, self.cell_key, self.sorted_index, self.status])
