"""Shared helpers of the benchmarks: median seconds per step after warm-up, and writing a table."""

import statistics
import time
from pathlib import Path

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


def write_table(path: Path, lines) -> None:
    """The table's lines, replacing ``path`` whole (a temporary file renamed over it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
