"""The error metrics of ``mpswarp.validation`` on inputs whose answer is known by construction."""

from pathlib import Path

import numpy as np
import pytest

from mpswarp import validation

DATA = Path(__file__).parent / "data" / "martin_moyce_1952.csv"


def test_martin_moyce_series():
    """The a = 2.25 in series up to T* = 2.8 is the four published points, in order."""
    t, z = validation.read_martin_moyce(DATA, "a225", t_star_max=2.8)
    assert t.tolist() == [0.832, 1.219, 1.997, 2.547]
    assert z.tolist() == [1.217, 1.474, 2.292, 2.995]
    assert len(validation.read_martin_moyce(DATA, "a1125")[0]) == 10
    with pytest.raises(ValueError, match="no series"):
        validation.read_martin_moyce(DATA, "a999")


def test_time_from_t_star():
    """T* = t sqrt(2 g / a): T* = 1 is sqrt(a / 2g)."""
    assert validation.time_from_t_star(1.0, 0.146, 9.8) == pytest.approx(np.sqrt(0.146 / 19.6))


def lattice(width, height, l0):
    """Particle centres of a block [0, width] x [0, height] on the lattice (k + 1/2) l0."""
    xs = (np.arange(round(width / l0)) + 0.5) * l0
    ys = (np.arange(round(height / l0)) + 0.5) * l0
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


def test_surge_front_of_the_undisturbed_column_is_a():
    """The column a x 2a at rest: the leading edge (centre + l0/2) is exactly a; retired particles are ignored."""
    a, l0 = 0.146, 0.146 / 20
    x = lattice(a, 2 * a, l0)
    assert validation.surge_front(x, l0) == pytest.approx(a)
    far = np.vstack([x, [[3 * a, 0.01]]])
    active = np.r_[np.ones(len(x), bool), False]
    assert validation.surge_front(far, l0, active) == pytest.approx(a)
    assert validation.surge_front(far, l0) == pytest.approx(3 * a + 0.5 * l0)


def test_front_errors():
    e = validation.front_errors([1.1, 2.0, 3.3], [1.0, 2.0, 3.0])
    assert e.rms == pytest.approx(np.sqrt((0.01 + 0 + 0.09) / 3))
    assert e.max == pytest.approx(0.3)
    assert e.mean_relative == pytest.approx((0.1 + 0 + 0.1) / 3)


def test_hydrostatic_metrics_on_an_exact_field():
    """P = rho g (H - y) on a lattice: the fit gives rho g H and slope -rho g; the floor band gives rho g H."""
    rho, g, h, l0 = 1000.0, 9.8, 0.48, 0.02
    x = lattice(0.4, h, l0)
    p = rho * g * (h - x[:, 1])
    p[x[:, 1] > h - l0] = 0.0  # the surface layer is clamped at 0, as in the solver
    bottom, slope = validation.bottom_pressure(x, p, 0.0, l0, 2.1 * l0, (0.05, 0.35))
    assert bottom == pytest.approx(rho * g * h, rel=1e-9)
    assert slope == pytest.approx(-rho * g, rel=1e-9)
    band = validation.floor_band_pressure(x, p, 0.0, 2.1 * l0, rho, g, (0.05, 0.35))
    assert band == pytest.approx(rho * g * h, rel=1e-9)
    assert validation.free_surface_level(x, l0) == pytest.approx(h)


def test_hydrostatic_metrics_keep_off_both_pairs_of_side_walls_in_3d():
    """A 3D tank whose particles within re of the z walls read 10 % low: with z_range the fit and
    the floor band see only the interior's exact field; across x alone they do not."""
    rho, g, h, l0, width = 1000.0, 9.8, 0.48, 0.02, 0.2
    re = 2.1 * l0
    xy = lattice(width, h, l0)
    zs = (np.arange(round(width / l0)) + 0.5) * l0
    x = np.column_stack([np.repeat(xy, len(zs), axis=0), np.tile(zs, len(xy))])
    p = rho * g * (h - x[:, 1])
    p[x[:, 1] > h - l0] = 0.0
    near_z_wall = (x[:, 2] < re) | (x[:, 2] > width - re)
    p[near_z_wall] *= 0.9
    inner = (re, width - re)
    bottom, slope = validation.bottom_pressure(x, p, 0.0, l0, re, inner, inner)
    assert bottom == pytest.approx(rho * g * h, rel=1e-9)
    assert slope == pytest.approx(-rho * g, rel=1e-9)
    band = validation.floor_band_pressure(x, p, 0.0, re, rho, g, inner, inner)
    assert band == pytest.approx(rho * g * h, rel=1e-9)
    # across x alone the disturbed particles are in: 4 of the 10 columns across z read 10 % low
    bottom_x, _ = validation.bottom_pressure(x, p, 0.0, l0, re, inner)
    assert bottom_x == pytest.approx(rho * g * h * (1 - 0.1 * 4 / 10), rel=1e-9)


def test_hydrostatic_history_refuses_a_tank_too_narrow_to_read():
    """hydrostatic_3d at l0 = 0.04 m: re = 0.084 m off each side wall of the 0.2 x 0.2 m tank
    leaves 0.032 m, under 2 l0 (across x, checked first, as across z): a clear error, not a fit
    through one column."""
    import dataclasses

    import mpswarp

    scene = dataclasses.replace(mpswarp.resolve_scene("hydrostatic_3d"), particle_spacing=0.04)
    sim = mpswarp.Simulation(scene, device="cpu")
    with pytest.raises(ValueError, match="too narrow across x .*0.032 m"):
        validation.hydrostatic_history(sim, 0.0, 0.02)


def test_hydrostatic_errors_average_after_settling():
    t = np.linspace(0.0, 2.0, 101)
    ref = 1000.0 * 9.8 * 0.48
    bottom = np.where(t < 1.0, 2 * ref, ref * (1.01 + 0.02 * np.sin(40 * t)))
    hist = validation.HydrostaticHistory(
        time=t, bottom=bottom, slope=np.full_like(t, -9800.0), floor_band=bottom, level=np.full_like(t, 0.48),
        speed_rms=np.zeros_like(t), speed_max=np.zeros_like(t), kinetic_energy=np.zeros_like(t),
        n_min=np.ones_like(t), n_max=np.ones_like(t))
    e = validation.hydrostatic_errors(hist, 0.48, 1000.0, 9.8, settle_time=1.0)
    assert e.bottom == pytest.approx(0.01, abs=2e-3)
    assert e.noise == pytest.approx(0.02 / np.sqrt(2), rel=0.1)
    assert e.slope == pytest.approx(0.0)
    assert e.level_drift == 0.0


def test_observed_order():
    h = np.array([0.04, 0.02, 0.01])
    assert validation.observed_order(h, 3.0 * h**2) == pytest.approx(2.0)
    assert validation.observed_order(h, -0.5 * h) == pytest.approx(1.0)  # sign ignored
    assert np.isnan(validation.observed_order([0.01], [0.1]))


def cube_lattice(side, l0, spacing_below=None):
    """A cube of side ``side`` lattice points about the origin, spacing l0 (in y below the centre
    layer ``spacing_below`` if given); returns the positions and the centre particle's index."""
    k = np.arange(side) - side // 2
    ys = k * l0 if spacing_below is None else np.where(k < 0, k * spacing_below, k * l0)
    x = np.stack(np.meshgrid(k * l0, ys, k * l0, indexing="ij"), axis=-1).reshape(-1, 3)
    return x, int(np.flatnonzero((x == 0.0).all(axis=1))[0])


def test_gradient_split_on_a_lattice():
    """On the cubic lattice, where sum_j (y_ij^2 / r^2) w = n0 / 3 exactly, a hydrostatic field's
    difference part is -rho g and the level part 0 (every neighbour has its mirror image); with
    the layers below squeezed and a uniform pressure, the difference part is 0 and the symmetric
    form's level part points down (more weight below), while P_min's is 0 (P_i = P_min,i)."""
    l0, re, rho_g = 0.01, 0.021, 9800.0
    x, centre = cube_lattice(7, l0)
    r = np.linalg.norm(x - x[centre], axis=1)
    near = (r > 0) & (r < re)
    n0 = float((re / r[near] - 1.0).sum())  # the lattice's own sum, not the model's
    targets = np.zeros(len(x), dtype=bool)
    targets[centre] = True
    everyone = np.ones(len(x), dtype=bool)
    p = 5000.0 - rho_g * x[:, 1]
    for form in ("symmetric", "pmin"):
        split = validation.gradient_split(x, p, everyone, targets, n0, re, 0.8 * l0, 1e-6 * l0, form)
        assert split.difference == pytest.approx(-rho_g, rel=1e-12)
        assert split.count == 1
        # (P_i + P_i), or (P_i - P_min,i) > 0, times sum_j y_ij w / r^2, which vanishes here
        assert abs(split.level) < 1e-9 * rho_g

    x, centre = cube_lattice(7, l0, spacing_below=0.95 * l0)
    targets = np.zeros(len(x), dtype=bool)
    targets[centre] = True
    p = np.full(len(x), 2000.0)
    sym = validation.gradient_split(x, p, everyone, targets, n0, re, 0.8 * l0, 1e-6 * l0, "symmetric")
    pmin = validation.gradient_split(x, p, everyone, targets, n0, re, 0.8 * l0, 1e-6 * l0, "pmin")
    assert sym.difference == 0.0 and pmin.difference == 0.0
    assert sym.level < -0.01 * rho_g  # 2 P sum_j y_ij w / r^2: the neighbours below weigh more
    assert pmin.level == 0.0
    with pytest.raises(ValueError, match="form"):
        validation.gradient_split(x, p, everyone, targets, n0, re, 0.8 * l0, 1e-6 * l0, "other")
    with pytest.raises(ValueError, match="no target"):
        validation.gradient_split(x, p, everyone, np.zeros(len(x), dtype=bool), n0, re, 0.8 * l0, 1e-6 * l0)
