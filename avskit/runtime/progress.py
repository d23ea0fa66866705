"""Progress of long work, for people: a rich bar on a terminal, plain lines elsewhere.

Library code reports what it is doing (:func:`stage` for a step with no count, a
:class:`Progress` for counted work); the command line decides how it is shown. On a
terminal (stderr a TTY) a rich bar; otherwise — ``nohup``, SLURM, a log file — one plain
line to stderr when the work starts and then every :data:`settings.interval` seconds
(done / total, rate, ETA and any extra figures, such as a running SR), and one at the end.
``avskit --quiet`` (:func:`set_quiet`) turns both off. Nothing here is imported at module
level beyond the standard library: rich is loaded only for a terminal bar.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Callable


@dataclass
class Settings:
    """How progress is shown (the CLI sets them; the defaults suit a library)."""

    quiet: bool = False
    #: seconds between plain progress lines (``AVSKIT_PROGRESS_INTERVAL``)
    interval: float = float(os.environ.get("AVSKIT_PROGRESS_INTERVAL", "10") or 10)


settings = Settings()


def set_quiet(quiet: bool = True) -> None:
    """Show no progress at all (``avskit --quiet``)."""
    settings.quiet = quiet


def stage(text: str) -> None:
    """Say what a step that has no count is doing (``loading scene syn_hard_1``), now."""
    if not settings.quiet:
        print(f"avskit: {text}", file=sys.stderr, flush=True)


def format_seconds(seconds: float) -> str:
    """``42s``, ``3m07s``, ``1h02m``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    m, s = divmod(s, 60)
    return f"{m}m{s:02d}s" if m < 60 else f"{m // 60}h{m % 60:02d}m"


class Progress:
    """Counted work: ``with Progress("episodes", total) as p: ... p.advance()``.

    ``extra()`` (optional) returns a short text shown after the counts (a running SR);
    ``unit`` names what is counted in the rate (``ep/s``). Outside a terminal, work that
    ends within ``quiet_s`` seconds prints nothing (0: a line at the start, for work that is
    long by nature, such as an evaluation).
    """

    def __init__(self, label: str, total: int | None, *, extra: Callable[[], str] | None = None,
                 unit: str = "/s", enabled: bool = True, quiet_s: float = 1.0) -> None:
        self.label, self.total, self.extra, self.unit = label, total, extra, unit
        self.enabled = enabled and not settings.quiet
        self.quiet_s = quiet_s
        self.lines = 0
        self.done = 0
        self.t0 = time.monotonic()
        self.last_line = self.t0
        self.bar = None
        self.task = None

    def __enter__(self) -> "Progress":
        if not self.enabled:
            return self
        if sys.stderr.isatty():
            self._start_bar()
        elif self.quiet_s <= 0:
            self._line()
        return self

    def _start_bar(self) -> None:
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)
        from rich.progress import Progress as RichProgress

        self.bar = RichProgress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"),
                                TimeRemainingColumn(), TextColumn("{task.fields[extra]}"),
                                console=Console(stderr=True), transient=False)
        self.bar.__enter__()
        self.task = self.bar.add_task(self.label, total=self.total, rate="", extra="")

    def advance(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if self.bar is not None:
            self.bar.update(self.task, advance=n, rate=self._rate(now), extra=self.extra() if self.extra else "")
        elif (now - self.last_line >= settings.interval if self.lines
              else now - self.t0 >= min(self.quiet_s, settings.interval) and self.quiet_s > 0):
            self._line(now)

    def report(self, done: int, total: int | None = None) -> None:
        """Set the count (a ``progress(done, total)`` callback of code that counts itself)."""
        if total is not None and total != self.total:
            self.total = total
            if self.bar is not None:
                self.bar.update(self.task, total=total)
        self.advance(done - self.done)

    def _rate(self, now: float) -> str:
        elapsed = max(now - self.t0, 1e-9)
        return f"{self.done / elapsed:.2f} {self.unit}" if self.done else ""

    def _line(self, now: float | None = None, final: bool = False) -> None:
        now = time.monotonic() if now is None else now
        self.last_line = now
        self.lines += 1
        elapsed = now - self.t0
        parts = [f"{self.done}/{self.total}" if self.total else str(self.done)]
        if self.total and self.done:
            parts[0] += f" ({100.0 * self.done / self.total:.1f}%)"
        if self.done and elapsed > 0:
            parts.append(self._rate(now))
            if self.total and not final and self.done < self.total:
                parts.append("ETA " + format_seconds((self.total - self.done) * elapsed / self.done))
        parts.append(("in " if final else "elapsed ") + format_seconds(elapsed))
        if self.extra is not None:
            text = self.extra()
            if text:
                parts.append(text)
        print(f"avskit: {self.label} " + ", ".join(parts), file=sys.stderr, flush=True)

    def __exit__(self, *exc) -> bool:
        if self.bar is not None:
            self.bar.__exit__(*exc)
        elif self.enabled and (self.lines or time.monotonic() - self.t0 >= self.quiet_s):
            self._line(final=True)
        return False
