"""The staged cell loop (a thread block per run of cubes, the neighbour cubes in shared memory)
against the cell loop's other form: the same pairs in the same order, so the same trajectory bit
for bit, whether a row's candidates come from the staged copy or, past its capacity, from global
memory."""

import numpy as np
import pytest
import warp as wp

import mpswarp
from conftest import small_scene

A = 0.146  # dam_break_2d's column width [m]


def trajectory(scene, device, staged, capacity=None, steps=30, reach_scale=1.0, split_layout=None):
    # On the CPU the staged form needs one solver thread (Warp's CPU tiles share one buffer).
    sim = mpswarp.Simulation(scene, device=device, search="cell-loop", workers=1, split_layout=split_layout)
    if staged:
        sim.solver.set_staged_cells(True, capacity)
    sim.solver.neighbor_grid.query_radius *= reach_scale  # the viscosity pass's reach
    x0 = sim.fluid_positions()
    sim.step(steps)
    assert sim.retired_count == 0
    # outside a step (particles not in cell order: nothing staged is read) as well
    counts = sim.solver.count_neighbors(wp.array(sim.model.initial_x, dtype=wp.vec3, device=sim.device))
    return x0, sim.fluid_positions(), sim.fluid_velocities(), counts


@pytest.mark.parametrize("name,l0,capacity,split_layout", [
    ("dam_break_2d", A / 10, None, None),  # the default capacity: every candidate staged
    ("dam_break_2d", A / 10, None, False),  # every particle sorted: walls and dummies staged too
    ("dam_break_3d", 0.04, 8, None),  # a row's first 8 candidates staged, the rest from global memory
])
def test_staged_cell_loop_is_the_cell_loop_bit_for_bit(name, l0, capacity, split_layout, device):
    scene = small_scene(name, particle_spacing=l0)
    x0, x_ref, u_ref, counts_ref = trajectory(scene, device, staged=False, split_layout=split_layout)
    _, x, u, counts = trajectory(scene, device, staged=True, capacity=capacity, split_layout=split_layout)
    assert np.abs(x_ref - x0).max() > 0.01 * l0  # the column has started to fall
    np.testing.assert_array_equal(x, x_ref)
    np.testing.assert_array_equal(u, u_ref)
    assert counts_ref[:100].min() > 0
    np.testing.assert_array_equal(counts, counts_ref)


def test_staged_cells_need_the_cell_loop_and_one_cpu_thread():
    scene = small_scene("dam_break_2d", particle_spacing=A / 10)
    sim = mpswarp.Simulation(scene, device="cpu", search="particle-loop")
    with pytest.raises(ValueError, match="the cell loop's"):
        sim.solver.set_staged_cells(True)
    sim = mpswarp.Simulation(scene, device="cpu", search="cell-loop", workers=2)
    with pytest.raises(ValueError, match="workers=1"):
        sim.solver.set_staged_cells(True)


def test_staged_rows_beyond_the_stage_read_global_memory(device):
    """A reach beyond one cube side (here the viscosity pass's, 1.6 cube sides) reaches rows two
    cubes away, which no block stages: they must be read from global memory, not mistaken for a
    staged row."""
    scene = small_scene("dam_break_3d", particle_spacing=0.04)
    _, x_ref, u_ref, _ = trajectory(scene, device, staged=False, steps=10, reach_scale=1.6)
    _, x, u, _ = trajectory(scene, device, staged=True, steps=10, reach_scale=1.6)
    np.testing.assert_array_equal(x, x_ref)
    np.testing.assert_array_equal(u, u_ref)
