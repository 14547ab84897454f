"""The step's neighbour lists: recorded by the density pass, read by P_min, the gradient and the
collision model.

References: the same run with every pass reading the grid (the lists must give its sums bit for
bit: same pairs, same order), and a brute-force float64 distance test of every pair.
"""

import numpy as np
import pytest

import mpswarp
from conftest import small_scene
from mpswarp.particles import DUMMY, FLUID, WALL


def scene_2d():
    return small_scene(particle_spacing=0.146 / 16)


def scene_3d(**physics):
    return small_scene("dam_break_3d", particle_spacing=0.025, **({"physics": physics} if physics else {}))


def run(scene, device, steps, lists, capacity=None, layout=None):
    sim = mpswarp.Simulation(scene, device=device, neighbor_list=lists)
    if capacity is not None:
        sim.model.list_capacity = capacity
    if capacity is not None or layout is not None:
        sim.set_neighbor_list(lists, layout)
    sim.step(steps)
    return sim


def assert_same_run(a, b):
    assert np.array_equal(a.particle_positions(), b.particle_positions())
    assert np.array_equal(a._by_id(a.state.particle_u), b._by_id(b.state.particle_u))
    assert np.array_equal(a.fluid_pressures(), b.fluid_pressures())


@pytest.mark.parametrize("case", ["2d", "3d", "3d-pmin", "2d-inviscid", "near-coincident"])
def test_lists_give_the_grid_loops_sums_bit_for_bit(case, device):
    """Positions, velocities and fluid pressures after 40 steps are those of the run whose passes
    all read the grid: the lists hold the same candidates in the same order (near_coincident_2d:
    pairs 1e-3 to 0.3 l0 apart, so the collision model acts from the first step)."""
    scene = {"2d": scene_2d, "3d": scene_3d, "ne": lambda: mpswarp.resolve_scene("near_coincident_2d")}[case[:2]]()
    if case == "3d-pmin":
        scene = scene_3d(pressure_gradient="pmin")
    if case == "2d-inviscid":
        scene = small_scene(particle_spacing=0.146 / 16,
                            physics={"kinematic_viscosity": 0.0, "artificial_viscosity": 0.0})
        assert scene.effective_viscosity == 0.0
    listed = run(scene, device, 40, True)
    assert listed.solver.neighbor_list
    assert_same_run(listed, run(scene, device, 40, False))


def list_of(sim, i):
    g = sim.solver.neighbor_grid
    count, index = g.list_count.numpy()[i], g.list_index.numpy()
    if sim.solver.list_layout == "slot-major":
        return index[i + sim.particle_count * np.arange(count)]
    return index[i * g.list_capacity: i * g.list_capacity + count]


def reading_order(sim):
    """Each slot's place in the order the grid loop reads a stencil. In the split layout: by row
    of the sort (from the last step's sorted fluid keys and the model's wall and dummy keys),
    within a row the fluid before the walls and dummies, then by slot; otherwise by slot."""
    m = sim.model
    nf = m.fluid_count
    slot = np.arange(m.particle_count)
    if not sim.solver.split:  # every particle sorted together: a row is one span
        return slot
    keys = np.concatenate([sim.solver.cell_key.numpy()[:nf], m.static_keys])
    row = keys // (m.grid_dims[0] * m.x_bins)
    return (row * 2 + (slot >= nf)) * m.particle_count + slot


def assert_lists_hold(sim, x, radius, kinds_kept):
    """Each fluid slot's list is every other slot of a kept kind within radius of it (float64
    brute force; pairs within 1e-5 of the radius left out, float32 may round them either way),
    in the grid loop's reading order."""
    kind = sim.state.particle_kind.numpy()
    fluid = np.flatnonzero(kind == FLUID)
    assert fluid.size > 0
    order = reading_order(sim)
    for i in fluid:
        r2 = ((x - x[i]) ** 2).sum(axis=1)
        r2[i] = np.inf
        sure = np.abs(r2 - radius**2) > 1e-5 * radius**2
        want = np.flatnonzero((r2 < radius**2) & sure & np.isin(kind, kinds_kept))
        got = list_of(sim, i)
        assert np.all(np.diff(order[got]) > 0), "the list is in the grid's reading order"
        np.testing.assert_array_equal(np.sort(got[sure[got]]), want)


@pytest.mark.parametrize("layout", ["slot-major", "particle-major"])
def test_lists_hold_exactly_the_neighbours_within_re(layout, device):
    """After a step, a fluid slot's list is every present particle within re of it at the
    temporary positions r* (what density, P_min and the gradient sum over), in the grid's
    reading order, in either layout. Walls hold no list."""
    sim = run(scene_3d(), device, 4, True, layout=layout)
    sim.step(1, check=False)  # the checks would bin the particles again: keep the step's keys
    assert sim.solver.list_layout == layout
    assert_lists_hold(sim, sim.solver.x_star.numpy().astype(np.float64), sim.model.re, [FLUID, WALL, DUMMY])


def test_the_list_layout_changes_no_result(device):
    """Slot-major and particle-major lists give the same run bit for bit; a layout that does
    not exist is refused by name."""
    scene = scene_2d()
    assert_same_run(run(scene, device, 20, True, layout="slot-major"),
                    run(scene, device, 20, True, layout="particle-major"))
    with pytest.raises(ValueError, match="layout must be"):
        mpswarp.Simulation(scene, device=device).set_neighbor_list(True, "cell-major")


def test_walls_with_no_fluid_in_their_cells_are_skipped(device):
    """A wall whose 3^d cells held no fluid particle at the step's build (numpy, from the
    positions) gets n = 0 and P = 0; every other wall has the grid run's number density and
    pressure bit for bit, and so has every wall within re + 0.2 l0 of a fluid particle (the
    ones a fluid particle can reach at r*)."""
    scene = scene_2d()
    listed, grid = run(scene, device, 3, True), run(scene, device, 3, False)
    m = listed.model
    x = listed.solver.x_sorted.numpy().astype(np.float64)
    kind = listed.state.particle_kind.numpy()
    by_id = listed.state.particle_id.numpy()
    cell = np.floor((x - m.grid_origin) / m.cell_size).astype(int)
    fluid_cells = cell[kind == FLUID]
    walls = np.flatnonzero(kind == WALL)
    skipped = np.array([not np.any(np.all(np.abs(fluid_cells - cell[w]) <= 1, axis=1)) for w in walls])
    nearest = np.sqrt([((x[kind == FLUID] - x[w]) ** 2).sum(axis=1).min() for w in walls])
    assert skipped.any() and (~skipped).any()
    assert not np.any(skipped & (nearest < m.re + 0.2 * m.l0))
    for name in ("particle_n", "particle_p"):
        a = getattr(listed.state, name).numpy()
        b = grid._by_id(getattr(grid.state, name))[by_id]  # the grid run's, in the listed run's slots
        assert np.all(a[walls[skipped]] == 0.0)
        np.testing.assert_array_equal(a[walls[~skipped]], b[walls[~skipped]])
    assert np.all(grid._by_id(grid.state.particle_n)[by_id][walls[skipped]] > 0.0)


@pytest.mark.parametrize("capacity", [4, 10])
def test_overflowing_lists_read_the_grid(capacity, device):
    """A list too small for its particle's neighbours is not truncated: that particle reads the
    grid in the passes after density, and the run is still the grid run bit for bit (2D interior
    particles have 12 neighbours: capacity 4 overflows everywhere, 10 at some particles only)."""
    scene = scene_2d()
    listed = run(scene, device, 30, True, capacity=capacity)
    count = listed.solver.neighbor_grid.list_count.numpy()
    kind = listed.state.particle_kind.numpy()
    over = count[kind == FLUID] > capacity
    assert over.any() and (capacity == 4 or not over.all())
    assert_same_run(listed, run(scene, device, 30, False))


def test_lanes_need_the_lists_off():
    sim = mpswarp.Simulation(scene_2d(), device="cpu")
    with pytest.raises(ValueError, match="neighbour lists"):
        sim.set_particle_lanes(3)
    sim.set_neighbor_list(False)
    sim.set_particle_lanes(3)
    with pytest.raises(ValueError, match="lanes per particle"):
        sim.set_neighbor_list(True)
