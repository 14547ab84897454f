"""The public driver: stepping, reading, and the device checks that stop a bad run."""

import numpy as np
import pytest

import mpswarp
from conftest import small_scene
from mpswarp import SimulationError
from mpswarp.particles import generate_particles


def tiny(**changes):
    return small_scene(particle_spacing=0.146 / 8, **changes)


def test_advance_and_read(device):
    sim = mpswarp.Simulation(tiny(), device=device)
    assert sim.time == 0.0
    sim.advance_to(0.01)
    assert sim.step_count == int(np.ceil(0.01 / sim.dt - 1e-6))
    assert sim.time == pytest.approx(sim.step_count * sim.dt)
    n = sim.fluid_count
    assert sim.fluid_positions().shape == (n, 2)
    assert sim.fluid_velocities().shape == (n, 2)
    assert sim.fluid_pressures().shape == (n,)
    assert sim.fluid_number_densities().shape == (n,)
    assert sim.fluid_velocities()[:, 1].mean() < 0.0  # the column falls at first
    kinds = sim.particle_kinds()
    assert np.all(kinds[:n] == mpswarp.FLUID) and set(np.unique(kinds[n:])) == {mpswarp.WALL, mpswarp.DUMMY}


def test_frames_at_output_rate(device):
    sim = mpswarp.Simulation(tiny(numerics={"output_fps": 100.0}), device=device)
    times = [f.time for f in sim.frames(end_time=0.035)]
    assert len(times) == 5  # 0, 0.01, 0.02, 0.03 and the end
    assert times[-1] == pytest.approx(0.035, abs=sim.dt)
    assert np.all(np.diff(times) > 0)


def with_particle(scene, index_velocity):
    """The scene's particles with one fluid particle given a velocity."""
    p = generate_particles(scene)
    i, v = index_velocity
    p.velocities[i, :2] = v
    return p


def test_margin_violation_stops_the_run(device):
    scene = tiny()
    v = 0.5 * scene.l0 / scene.time_step  # half a spacing per step: beyond the 0.2 l0 margin
    sim = mpswarp.Simulation(scene, device=device, particles=with_particle(scene, (3, [v, 0.0])))
    with pytest.raises(SimulationError, match=r"step 0: .*margin 0.2 l0.*particle 3"):
        sim.step(1)


def test_escaped_particle_is_an_error_by_default(device):
    scene = tiny(numerics={"escaped": "error"})
    top = max(b.max[1] for b in scene.fluid)
    i = int(np.argmax(generate_particles(scene).positions[: 128, 1]))
    v = 0.15 * scene.l0 / scene.time_step  # inside the margin, fast enough to leave through the top
    sim = mpswarp.Simulation(scene, device=device, particles=with_particle(scene, (i, [0.0, v])))
    steps = 2 * int((scene.tank.max[1] + scene.tank.headroom - top) / (v * scene.time_step))  # gravity slows it
    with pytest.raises(SimulationError, match=rf"left the simulation box .*particle {i}"):
        sim.step(steps)


def test_escaped_particle_retired_when_scene_says(device):
    scene = tiny(numerics={"escaped": "retire"})
    i = int(np.argmax(generate_particles(scene).positions[: 128, 1]))
    v = 0.15 * scene.l0 / scene.time_step
    sim = mpswarp.Simulation(scene, device=device, particles=with_particle(scene, (i, [0.0, v])))
    steps = 2 * int((scene.tank.max[1] + scene.tank.headroom) / (v * scene.time_step))
    sim.step(steps)
    assert sim.retired_count == 1
    frame = sim.snapshot()
    assert not frame.active[i] and frame.active.sum() == sim.fluid_count - 1
    assert sim.particle_kinds()[i] == mpswarp.RETIRED


def test_nan_stops_the_run(device):
    sim = mpswarp.Simulation(tiny(), device=device)
    x = sim.state.particle_x.numpy()
    x[5] = np.nan
    sim.state.particle_x.assign(x)
    with pytest.raises(SimulationError, match="non-finite"):
        sim.step(1)


def test_graph_replays_after_a_recapture_and_a_diagnostic_grid(cuda_device):
    """The captured steps replay only from a state whose grid and lists the last step built: a
    recapture after an odd number of replays (changing a setting drops the graphs) starts from the
    right state, and a diagnostic grid build between replays (count_neighbors, with the lists
    marked stale as a fast step marks them) sends the next step through the launches, which build
    the grid again first. The run stays the uncaptured one (to float32 rounding: the rebuilt grid
    may order a row's particles differently)."""
    import warp as wp

    # a strong viscosity, so that a viscosity pass over the wrong grid shows
    scene = small_scene(particle_spacing=0.146 / 16, physics={"artificial_viscosity": 0.1})
    plain = mpswarp.Simulation(scene, device=cuda_device, use_graph=False)
    plain.step(16)
    sim = mpswarp.Simulation(scene, device=cuda_device)
    assert sim.use_graph
    sim.step(4)  # one step of launches, then 3 replays: the other state than the captures began at
    sim.set_neighbor_list(True)  # the graphs are captured again, from the state after 4 steps
    sim.step(5)
    x = wp.array(sim.model.initial_x, dtype=wp.vec3, device=cuda_device)
    assert sim.solver.count_neighbors(x).max() > 0
    sim.solver.neighbor_grid.list_stale.fill_(1)  # the next viscosity pass reads the grid
    sim.step(7)
    assert sim.step_count == plain.step_count
    assert np.abs(sim.particle_positions() - plain.particle_positions()).max() < 1e-5 * scene.l0
