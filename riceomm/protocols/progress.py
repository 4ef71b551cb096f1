"""Progress of a long run: a bar with ETA in a terminal, plain lines in a log."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total_steps: int, label: str = "", stream=None, start_step: int = 0):
        self.total, self.label = max(int(total_steps), 1), label
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0, self.s0 = time.monotonic(), start_step
        self._last_decile = -1

    def update(self, step: int, extra: str = "") -> None:
        frac = min(step / self.total, 1.0)
        el = time.monotonic() - self.t0
        rate = (step - self.s0) / el if el > 0 and step > self.s0 else 0.0
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        msg = (f"{self.label} {100 * frac:5.1f}% step {step}/{self.total} "
               f"{rate:7.1f} steps/s ETA {_fmt(eta)} {extra}")
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {msg}")
            self.stream.flush()
        else:
            decile = int(10 * frac)
            if decile != self._last_decile:
                self._last_decile = decile
                print(msg, file=self.stream, flush=True)

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _fmt(seconds: float) -> str:
    if seconds != seconds:
        return "--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"
