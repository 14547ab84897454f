"""The production step on CUDA against a straightforward baseline, with a per-kernel breakdown.

- production: the scene's dense cell grid, particle loop, particles in cell order with the
  stencil clipped to reach by x-slabs, neighbour lists recorded by the density pass for the
  passes after it, whole step (grid build included) captured in a CUDA graph and replayed,
  flags read once per frame; also without the lists (every pass reads the grid) and with whole
  cubes (x_bins = 1, the seed's stencil, no lists);
- baseline: wp.HashGrid queries in original particle order, one thread per particle, kernels
  launched one by one (no graph).

Both run in the same process on the same device; the ratio is what to quote. Also reports the
real-time factor (simulated seconds per wall second) of dam_break_3d at l0 = 0.01 and 0.005 m, at
the scene's time step and at twice it (c dt / l0 = 0.8), each next to its surge-front error
against Martin & Moyce's experiment.

    python3 benchmarks/gpu_step.py --device cuda:0 [--l0 0.0029]
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import defaultdict
from pathlib import Path

import warp as wp

import mpswarp
from accuracy import MARTIN_MOYCE, T_STAR_MAX
from mpswarp import validation
from timing import seconds_per_step

RESULTS = Path(__file__).parent / "results"


def breakdown(sim, steps=10):
    """Per-kernel GPU time of an un-captured step (Warp's activity timing)."""
    sim.use_graph = False
    sim.step(2)
    wp.synchronize_device(sim.device)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    sim.step(steps, check=False)
    wp.synchronize_device(sim.device)
    results = wp.timing_end()
    per = defaultdict(float)
    for r in results:
        per[r.name.split("(")[0][:60]] += r.elapsed / steps
    return sorted(per.items(), key=lambda kv: -kv[1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--l0", type=float, default=0.0025, help="spacing of the large dam_break_3d [m]")
    ap.add_argument("--rtf-l0", type=float, nargs="+", default=[0.01, 0.005],
                    help="spacings of the real-time-factor table [m] (the first also gets a breakdown)")
    ap.add_argument("--steps", type=int, default=50)
    args = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    dev = wp.get_device(args.device)
    base_scene = mpswarp.resolve_scene("dam_break_3d")
    lines = [f"# CUDA step: {dev.name} ({dev.alias})", ""]

    scene = dataclasses.replace(base_scene, particle_spacing=args.l0)
    prod = mpswarp.Simulation(scene, device=dev)
    t_prod = seconds_per_step(prod, args.steps, 5)
    fps_prod = prod.fluid_count / t_prod
    x_prod = prod.fluid_positions()
    del prod
    # Every pass reading the grid's clipped stencil (no neighbour lists).
    grid_only = mpswarp.Simulation(scene, device=dev, neighbor_list=False)
    t_grid = seconds_per_step(grid_only, args.steps, 5)
    x_grid = grid_only.fluid_positions()
    del grid_only
    # The same step reading every particle of the 3^3 cubes (the seed's stencil, no x-slabs).
    cubes = mpswarp.Simulation(scene, device=dev, x_bins=1, neighbor_list=False)
    t_cubes = seconds_per_step(cubes, args.steps, 5)
    del cubes
    base = mpswarp.Simulation(scene, device=dev, grid="hash", use_graph=False)
    t_base = seconds_per_step(base, args.steps, 5)
    fps_base = base.fluid_count / t_base
    x_base = base.fluid_positions()
    n_fluid, n_all = base.fluid_count, base.particle_count
    del base
    lines += [f"dam_break_3d, l0 = {args.l0} m: {n_all:,} particles, {n_fluid:,} fluid", "",
              "| variant | ms/step | fluid particle-steps/s | ratio |", "|---|---:|---:|---:|",
              f"| production (dense, clipped stencil, neighbour lists, graph) | {t_prod * 1e3:.3f} | {fps_prod:.3g} | {t_base / t_prod:.2f} |",
              f"| production without lists (every pass reads the grid) | {t_grid * 1e3:.3f} | {n_fluid / t_grid:.3g} | {t_base / t_grid:.2f} |",
              f"| production with whole cubes (x_bins = 1, no lists) | {t_cubes * 1e3:.3f} | {n_fluid / t_cubes:.3g} | {t_base / t_cubes:.2f} |",
              f"| baseline (hash, no graph) | {t_base * 1e3:.3f} | {fps_base:.3g} | 1.00 |", "",
              f"Trajectories after the same steps agree to {abs(x_prod - x_base).max():.2e} m (production and "
              f"baseline) and {abs(x_prod - x_grid).max():.2e} m (with and without lists: 0 is bit for bit).", ""]

    for l0 in (args.l0, args.rtf_l0[0]):
        sim = mpswarp.Simulation(dataclasses.replace(base_scene, particle_spacing=l0), device=dev)
        rows = breakdown(sim)
        total = sum(v for _, v in rows)
        lines += [f"Per-kernel GPU time of one un-captured production step, l0 = {l0} m "
                  f"({sim.particle_count:,} particles):", "",
                  "| kernel | ms | share |", "|---|---:|---:|"]
        lines += [f"| {k} | {v:.3f} | {100 * v / total:.1f} % |" for k, v in rows]
        lines += [f"| total | {total:.3f} | |", ""]
        del sim

    t_ref, z_ref = validation.read_martin_moyce(MARTIN_MOYCE, "a225", t_star_max=T_STAR_MAX)
    width = base_scene.fluid[0].max[0] - base_scene.fluid[0].min[0]
    lines += ["Real-time factor (simulated s per wall s), column 0.25 x 0.2 x 0.5 m, with the surge front's "
              "error against Martin & Moyce (1952, a = 2.25 in series, T* <= 2.8; RMS and largest |Z_sim - Z_exp| "
              "in units of the column width) of the production run at that dt:", "",
              "| l0 [m] | particles | fluid | c dt / l0 | neighbour lists | lanes per particle | dt [s] | ms/step | "
              "real-time factor | front RMS / a | front max / a |",
              "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for l0 in args.rtf_l0:
        for courant in (base_scene.numerics.courant_sound, 0.8):
            scene = dataclasses.replace(base_scene, particle_spacing=l0,
                                        numerics=dataclasses.replace(base_scene.numerics, courant_sound=courant))
            sim = mpswarp.Simulation(scene, device=dev)
            err = validation.front_errors(validation.surge_front_history(sim, t_ref, width), z_ref)
            # the default (lists, one thread per particle); at the scene's dt also the grid in every
            # pass, with one thread per particle and with one thread per row of cells per particle
            variants = [(True, 1)]
            if courant == base_scene.numerics.courant_sound:
                variants += [(False, 1), (False, 3 ** (sim.model.dimension - 1))]
            for lists, lanes in variants:
                sim.set_particle_lanes(1)
                sim.set_neighbor_list(lists)
                sim.set_particle_lanes(lanes)
                t = seconds_per_step(sim, 100, 5)
                front = f"{err.rms:.3f} | {err.max:.3f}" if lists else "same | same"
                lines.append(f"| {l0} | {sim.particle_count:,} | {sim.fluid_count:,} | {courant:g} | "
                             f"{'yes' if lists else 'no'} | {lanes} | {sim.dt:.3g} | {t * 1e3:.3f} | {sim.dt / t:.2f} | "
                             f"{front} |")
            del sim
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"gpu_step_{dev.alias.replace(':', '')}.md").write_text(text)


if __name__ == "__main__":
    main()
