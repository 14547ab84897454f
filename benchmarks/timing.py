"""Shared timing helper of the benchmarks: median seconds per step after warm-up."""

import statistics
import time

import warp as wp


def seconds_per_step(sim, steps: int, repeats: int, warmup: int = 3) -> float:
    """Median wall seconds per step of ``repeats`` runs of ``steps`` steps, device synchronised.

    The warm-up steps compile the kernels, allocate and (on CUDA) capture the graph; the device
    checks run once at the end, outside the timed runs.
    """
    sim.step(warmup)
    times = []
    for _ in range(repeats):
        wp.synchronize_device(sim.device)
        t0 = time.perf_counter()
        sim.step(steps, check=False)
        wp.synchronize_device(sim.device)
        times.append((time.perf_counter() - t0) / steps)
    sim.check()
    return statistics.median(times)
