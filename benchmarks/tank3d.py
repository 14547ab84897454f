"""The 3D still tank against rho g H: floor pressure, the profile's slope, noise and cost.

``hydrostatic_3d``'s geometry (0.48 m of water in a tank 0.2 x 0.6 x 0.2 m) at each spacing, for
the gradient forms and Courant numbers c dt / l0 given. After ``--settle`` s the run is sampled
every 0.02 s to ``--end`` s (``validation.hydrostatic_history``: the profile fit and the floor band
keep re off all four side walls) and reads, against rho g H = 4,704 Pa and rho g:

- floor: the profile fit's floor pressure, time-averaged;
- slope: -dP/dy / (rho g) - 1, time-averaged (the pressure's gradient through the water);
- floor band: the particles within re of the floor, each carried to it by rho g y;
- noise: the floor pressure's standard deviation over time;
- residual speed: RMS fluid speed / sqrt(2 g H);
- the pressure gradient split in two (``validation.hydrostatic_gradient_split``, over the fit's
  particles that are also re off the floor; every SPLIT_EVERY-th sample after settling): the
  field's slope, -(its difference part) / (rho g) - 1, and the level term's share of the weight,
  -(level part) / (rho g), which the symmetric form adds in proportion to P_i where a particle's
  neighbours lie unevenly;

beside the wall time per simulated second (stepping and the metric reads but the splits; kernels
compiled first).

    python3 benchmarks/tank3d.py [--device cpu] [--l0 0.02 0.01] [--gradient symmetric pmin] [--courant 0.4 0.8]

Writes benchmarks/results/tank3d_<device>.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import warp as wp

import mpswarp
from accuracy import SAMPLE_INTERVAL, device_name
from mpswarp import validation
from timing import write_table

RESULTS = Path(__file__).parent / "results"
SPLIT_EVERY = 10  # samples (0.2 s): 11 splits from 2 to 4 s, seconds each at 45k particles


def run_still_tank(dev, scene, settle: float, end: float):
    """One still tank run to ``end`` s: (the simulation, its errors after ``settle`` s against
    rho g H, wall seconds of the stepping and metric reads but the gradient splits)."""
    sim = mpswarp.Simulation(scene, device=dev)
    sim.step(2)  # compile and, on CUDA, capture before the clock starts
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    hist = validation.hydrostatic_history(sim, end, SAMPLE_INTERVAL, split_every=SPLIT_EVERY, split_from=settle)
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - t0 - hist.split_seconds
    err = validation.hydrostatic_errors(hist, scene.fluid_height, scene.physics.density, scene.gravity_magnitude,
                                        settle)
    return sim, err, wall


def still_tank_3d(dev, spacings, gradients=("symmetric",), courants=(None, 0.8), settle=2.0, end=4.0) -> list[str]:
    """The table's lines (markdown) for every spacing x gradient form x c dt / l0 (None: the
    scene's own)."""
    base = mpswarp.resolve_scene("hydrostatic_3d")
    depth = base.fluid_height
    rho, g = base.physics.density, base.gravity_magnitude
    lines = [f"Still tank in 3D (hydrostatic_3d, {depth} m deep) on {device_name(dev)}: sampled every "
             f"{SAMPLE_INTERVAL:g} s from {settle:g} to {end:g} s, against rho g H = {rho * g * depth:,.0f} Pa "
             "(floor, floor band, noise) and rho g (slope); the fit and the floor band keep re off the four "
             "side walls.", "",
             "| l0 [m] | gradient | c dt / l0 | particles | fluid | floor | slope | floor band | noise | "
             "RMS speed / sqrt(2 g H) | field's slope | level term | wall s per simulated s |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    # every scene checked before the first runs (a spacing that does not divide the tank fails
    # now, not after the spacings before it have run)
    scenes = [dataclasses.replace(base, particle_spacing=l0).with_overrides(
        physics=dict(pressure_gradient=gradient),
        courant_sound=base.numerics.courant_sound if courant is None else courant).validate()
        for l0 in spacings for gradient in gradients for courant in courants]
    for scene in scenes:
        sim, err, wall = run_still_tank(dev, scene, settle, end)
        lines.append(f"| {scene.particle_spacing:g} | {scene.physics.pressure_gradient} | "
                     f"{scene.numerics.courant_sound:g} | {sim.particle_count:,} | {sim.fluid_count:,} | "
                     f"{err.bottom:+.2%} | {err.slope:+.2%} | {err.floor_band:+.2%} | {err.noise:.2%} | "
                     f"{err.speed_rms:.2e} | {err.field_slope:+.2%} | {err.level_term:+.2%} | {wall / end:.3g} |")
        print(lines[-1], flush=True)
        del sim
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    # (0.04 m leaves a single column between the z walls' re bands: hydrostatic_history refuses it)
    ap.add_argument("--l0", type=float, nargs="+", default=[0.02], help="particle spacings [m]")
    ap.add_argument("--gradient", nargs="+", default=["symmetric", "pmin"], choices=mpswarp.scene.GRADIENT_FORMS)
    ap.add_argument("--courant", type=float, nargs="+", default=[0.4, 0.8], help="c dt / l0 values")
    ap.add_argument("--settle", type=float, default=2.0, help="seconds before the averaging starts")
    ap.add_argument("--end", type=float, default=4.0, help="simulated seconds in all")
    args = ap.parse_args(argv)
    if not 0.0 <= args.settle < args.end:
        ap.error("--settle must be at least 0 and below --end")
    wp.config.log_level = wp.LOG_WARNING
    dev = wp.get_device(args.device)
    lines = ["# 3D still tank: floor pressure, slope and noise against cost", "",
             f"`python3 benchmarks/tank3d.py --device {args.device} --l0 {' '.join(f'{v:g}' for v in args.l0)} "
             f"--gradient {' '.join(args.gradient)} --courant {' '.join(f'{v:g}' for v in args.courant)}`, "
             f"Warp {wp.__version__}.", ""]
    lines += still_tank_3d(dev, args.l0, args.gradient, args.courant, args.settle, args.end)
    write_table(RESULTS / f"tank3d_{dev.alias.replace(':', '')}.md", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
