"""A one-line progress bar on stderr, shared by ``mpswarp run`` and the headless demo."""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """``[#####.....] <label>``, redrawn in place on a terminal, a line every 5 s otherwise.

    Args:
        total: The amount that fills the bar (simulated seconds, frames).
        stream: Where to write; stderr by default.
        width: Characters of the bar.
    """

    def __init__(self, total: float, stream=None, width: int = 30):
        self.total = total
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self._last = 0.0

    @property
    def elapsed(self) -> float:
        """Wall seconds since the bar was made."""
        return max(time.perf_counter() - self.start, 1e-9)

    def draw(self, done: float, label: str, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last < (0.1 if self.tty else 5.0):
            return
        self._last = now
        frac = min(1.0, done / self.total) if self.total > 0 else 1.0
        filled = int(frac * self.width)
        line = f"[{'#' * filled}{'.' * (self.width - filled)}] {label}"
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


class RunProgress(ProgressBar):
    """Simulated time against the end time, steps and steps per second."""

    def update(self, sim_time: float, steps: int, force: bool = False) -> None:
        self.draw(sim_time, f"t = {sim_time:.3f} / {self.total:.3f} s  {steps} steps  "
                            f"{steps / self.elapsed:,.0f} steps/s", force)


class FrameProgress(ProgressBar):
    """Frames written against the frames asked for, with the simulated time and frames per second."""

    def __init__(self, total: int, stream=None, width: int = 30):
        super().__init__(max(int(total), 1), stream, width)

    def update(self, frame: int, sim_time: float, force: bool = False) -> None:
        self.draw(frame, f"frame {frame} / {self.total}  t = {sim_time:.3f} s  "
                         f"{frame / self.elapsed:.1f} frames/s", force)
