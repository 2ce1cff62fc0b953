"""Progress of a long command: runs done, rate, ETA, one line per step on stderr.

Lines rather than a redrawn bar, so a log file or a CI console reads the same as a terminal.
Runs found already done (a resumed study) count as done but not in the rate.
"""

from __future__ import annotations

import sys
import time

__all__ = ["RunProgress"]


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class RunProgress:
    """Reports ``name: done/total runs (pct), rate runs/s, ETA`` after every step.

    ``quiet`` prints nothing but the final summary line; ``stream`` defaults to stderr.
    """

    def __init__(self, name: str, *, quiet: bool = False, stream=None) -> None:
        self.name = name
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.total = 0
        self.done = 0
        self.skipped = 0
        self.t0 = time.perf_counter()

    def _print(self, msg: str) -> None:
        print(f"{self.name}: {msg}", file=self.stream, flush=True)

    def start(self, total: int, *, skipped: int = 0) -> None:
        """Begin: ``total`` runs, of which ``skipped`` are already done."""
        self.total, self.done, self.skipped = int(total), int(skipped), int(skipped)
        self.t0 = time.perf_counter()
        if skipped and not self.quiet:
            self._print(f"{skipped}/{total} runs already stored, resuming")

    def note(self, msg: str) -> None:
        """A line that is not a step (unless quiet)."""
        if not self.quiet:
            self._print(msg)

    @property
    def rate(self) -> float:
        """Runs per second computed in this process (stored runs excluded)."""
        dt = time.perf_counter() - self.t0
        ran = self.done - self.skipped
        return ran / dt if dt > 0 and ran > 0 else float("nan")

    def advance(self, n: int, what: str = "") -> None:
        """``n`` more runs done (``what``: the step's label)."""
        self.done += int(n)
        if self.quiet:
            return
        rate = self.rate
        left = self.total - self.done
        eta = _duration(left / rate) if rate == rate and rate > 0 else "?"
        pct = 100.0 * self.done / self.total if self.total else 100.0
        tail = f" ({what})" if what else ""
        self._print(f"{self.done}/{self.total} runs ({pct:.0f} %), {rate:.1f} runs/s, "
                    f"ETA {eta}{tail}")

    def finish(self) -> str:
        """Print (unless quiet) and return the one-line summary."""
        wall = time.perf_counter() - self.t0
        ran = self.done - self.skipped
        line = f"{ran} runs in {_duration(wall)}"
        if ran and wall > 0:
            line += f" ({ran / wall:.1f} runs/s)"
        if self.skipped:
            line += f", {self.skipped} already stored"
        if not self.quiet:
            self._print(line)
        return line
