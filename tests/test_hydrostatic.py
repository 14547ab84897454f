"""A still tank settles to the hydrostatic pressure P(y) = rho g (H - y).

Reference: rho g (H - y), H the fill height (the free surface lies half a spacing above the top
particle centres). The explicit solver's pressure carries acoustic noise, so pressures are
averaged over 0.4 s after 0.4 s of settling; tolerances are tied to l0 / H = 1/20.
"""

import numpy as np
import pytest

import mpswarp
from conftest import small_scene
from mpswarp import validation

RHO, G, H, L0 = 1000.0, 9.8, 0.1, 0.005
# A viscous liquid settles within the test's 0.4 s (H^2 / nu ~ 1 s); rho g (H - y) does not depend on nu.
NU = 0.01


def settle(form, device, grid="dense"):
    s = small_scene("hydrostatic_2d", particle_spacing=L0, tank={"max": [0.1, 0.15], "headroom": 0.05},
                    fluid=[mpswarp.FluidBlock(min=[0.0, 0.0], max=[0.1, H])],
                    physics={"pressure_gradient": form, "kinematic_viscosity": NU}, numerics={"grid": grid})
    sim = mpswarp.Simulation(s, device=device)
    sim.advance_to(0.4)
    kinds = sim.particle_kinds()
    x_all = sim.particle_positions()
    floor = (kinds == mpswarp.WALL) & (np.abs(x_all[:, 1] + 0.5 * L0) < 1e-6) & (x_all[:, 0] > 0) & (x_all[:, 0] < 0.1)
    fluid_p, floor_p, tops, speeds = [], [], [], []
    y0 = sim.fluid_positions()[:, 1].copy()
    while sim.time < 0.8:
        sim.step(25)
        fluid_p.append(sim.fluid_pressures())
        floor_p.append(sim.particle_pressures()[floor])
        x = sim.fluid_positions()
        tops.append(np.sort(x[:, 1])[-20:].mean())  # the top layer (20 columns)
        speeds.append(np.abs(sim.fluid_velocities()).max())
    return sim, y0, np.mean(fluid_p, axis=0), np.mean(floor_p), np.array(tops), np.array(speeds)


# Tolerance on the pressure profile, as a fraction of rho g H, at l0 / H = 1/20. The (P_j - P_min,i)
# form reads 5-8 % high through the column (P_min,i shifts every pair's pressure difference).
TOLERANCE = {"symmetric": 0.06, "pmin": 0.10}
SPLIT_BALANCE = {"symmetric": 0.01, "pmin": 0.03}


@pytest.mark.parametrize("form", ["symmetric", "pmin"])
def test_hydrostatic_pressure(form, device):
    sim, y0, p, p_floor, tops, speeds = settle(form, device)
    rho_g_h = RHO * G * H
    layers = np.round(y0 / L0 - 0.5).astype(int)
    # The interior profile, layer by layer (the layers touching the floor and the surface are
    # boundary layers of the discretisation and are checked through the fit and the floor).
    inner = range(3, layers.max() - 2)
    y = np.array([(k + 0.5) * L0 for k in inner])
    mean = np.array([p[layers == k].mean() for k in inner])
    assert np.all(np.abs(mean - RHO * G * (H - y)) < TOLERANCE[form] * rho_g_h), mean
    # The bottom pressure: the profile's straight-line fit at y = 0, and the floor's wall layer.
    slope, bottom = np.polyfit(y, mean, 1)
    assert slope == pytest.approx(-RHO * G, rel=0.05)
    assert bottom == pytest.approx(rho_g_h, rel=TOLERANCE[form])
    assert p_floor == pytest.approx(RHO * G * (H + 0.5 * L0), rel=0.10)
    # Still water: every particle inside the tank, the surface level and (nearly) at rest.
    x = sim.fluid_positions()
    assert np.all((x[:, 0] > 0) & (x[:, 0] < 0.1) & (x[:, 1] > 0) & (x[:, 1] < 0.15))
    assert np.ptp(x[np.argsort(x[:, 1])[-20:], 1]) < 0.5 * L0  # the top layer stays flat
    assert np.ptp(tops) < 0.05 * L0  # and does not drift or slosh
    assert speeds.max() < 0.05 * np.sqrt(2 * G * H)
    # The weight is carried by seed eq. 10 as a brute-force sum over the settled state reads it
    # (validation.gradient_split: the pressure field's slope plus the form's level term).
    split = validation.hydrostatic_gradient_split(sim)
    assert split.difference + split.level == pytest.approx(-RHO * G, rel=SPLIT_BALANCE[form])


def test_hydrostatic_pressure_3d(device):
    """A 0.1 m cube of still water in 3D (l0 = 0.01 m, H / l0 = 10), sampled every 0.02 s and
    averaged from 0.4 to 0.8 s (validation.hydrostatic_history: the fit keeps re off all four side
    walls): the floor pressure within 6 % of rho g H and the profile's slope within 6 % of rho g
    (-3.5 % and -4.2 % on the CPU), noise under 3 % of rho g H, the surface level still, and the
    brute-force gradient sum over the settled state carrying the weight within 1 % (0.5 %)."""
    h = 0.1
    s = small_scene("hydrostatic_3d", particle_spacing=0.01, tank={"max": [0.1, h + 0.05, 0.1], "headroom": 0.05},
                    fluid=[mpswarp.FluidBlock(min=[0.0, 0.0, 0.0], max=[0.1, h, 0.1])],
                    physics={"kinematic_viscosity": NU})
    sim = mpswarp.Simulation(s, device=device)
    history = validation.hydrostatic_history(sim, 0.8, 0.02)
    e = validation.hydrostatic_errors(history, h, RHO, G, settle_time=0.4)
    assert abs(e.bottom) < 0.06 and abs(e.slope) < 0.06, e
    assert e.noise < 0.03 and e.level_drift < 0.05 * 0.01 / h and e.speed_rms < 0.01, e
    x = sim.fluid_positions()
    assert np.all((x > 0.0) & (x < [0.1, h + 0.05, 0.1]))
    split = validation.hydrostatic_gradient_split(sim)
    assert split.difference + split.level == pytest.approx(-RHO * G, rel=0.01)
