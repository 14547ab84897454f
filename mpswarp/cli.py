"""Command line: ``mpswarp run [SCENE]``, ``mpswarp scenes``, ``mpswarp demo``."""

from __future__ import annotations

import argparse
import sys
import time

from .errors import SceneError, SimulationError


class Progress:
    """A one-line progress bar on stderr: simulated time, steps and steps per second."""

    def __init__(self, end_time: float, stream=None, width: int = 30):
        self.end_time = end_time
        self.stream = stream or sys.stderr
        self.width = width
        self.start = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0

    def update(self, sim_time: float, steps: int, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last < (0.1 if self.tty else 5.0):
            return
        self._last = now
        frac = min(1.0, sim_time / self.end_time) if self.end_time > 0 else 1.0
        filled = int(frac * self.width)
        rate = steps / max(now - self.start, 1e-9)
        line = (f"[{'#' * filled}{'.' * (self.width - filled)}] t = {sim_time:.3f} / {self.end_time:.3f} s"
                f"  {steps} steps  {rate:,.0f} steps/s")
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _add_sim_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default=None,
                   help="scene file (.toml) or built-in scene name (default: dam_break_2d)")
    p.add_argument("--device", default=None, help="Warp device: cpu or cuda:0 (default: Warp's default)")
    p.add_argument("--grid", choices=("dense", "hash"), default=None, help="neighbour grid (default: the scene's)")
    p.add_argument("--search", choices=("particle-loop", "cell-loop", "all-pairs"), default=None,
                   help="neighbour loop (default: the scene's)")
    p.add_argument("--end-time", type=float, default=None, help="simulated time to stop at [s]")


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mpswarp", description="Explicit MPS fluid simulation on NVIDIA Warp")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scene to its end time")
    _add_sim_arguments(run)
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(handler=cmd_run)

    scenes = sub.add_parser("scenes", help="list the built-in scenes")
    scenes.set_defaults(handler=cmd_scenes)
    return parser


def _make_simulation(args):
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from .scene import resolve_scene
    from .simulation import Simulation

    scene = resolve_scene(args.scene)
    if args.end_time is not None:
        if not args.end_time > 0:
            raise SceneError("--end-time", f"must be positive, got {args.end_time}")
        scene = scene.with_overrides(end_time=args.end_time)
    if args.device is not None:
        try:
            wp.get_device(args.device)
        except (RuntimeError, ValueError) as e:
            raise SceneError("--device", f"no Warp device {args.device!r} here ({e})") from None
    return Simulation(scene, device=args.device, grid=args.grid, search=args.search)


def cmd_run(args) -> int:
    sim = _make_simulation(args)
    print(sim.describe(), file=sys.stderr)
    end = sim.scene.numerics.end_time
    progress = None if args.quiet else Progress(end)
    start = time.perf_counter()
    for frame in sim.frames(end_time=end):
        if progress:
            progress.update(frame.time, frame.step)
    wall = time.perf_counter() - start
    if progress:
        progress.update(sim.time, sim.step_count, force=True)
        progress.close()
    print(summary_line(sim, wall))
    return 0


def summary_line(sim, wall: float) -> str:
    rate = sim.particle_count * sim.step_count / max(wall, 1e-9)
    fluid_rate = sim.fluid_count * sim.step_count / max(wall, 1e-9)
    retired = f", {sim.retired_count} retired" if sim.retired_count else ""
    return (f"{sim.scene.name}: {sim.particle_count} particles ({sim.fluid_count} fluid{retired}), "
            f"{sim.step_count} steps to t = {sim.time:.4g} s, wall {wall:.2f} s, "
            f"{rate:.3g} particle-steps/s ({fluid_rate:.3g} fluid)")


def cmd_scenes(args) -> int:
    from .scene import builtin_scenes, load_scene

    for name, path in sorted(builtin_scenes().items()):
        print(f"{name:20s} {load_scene(path).description}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        print("mpswarp: interrupted", file=sys.stderr)
        return 130
    except (SceneError, SimulationError, OSError) as e:
        if args.debug:
            raise
        print(f"mpswarp: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
