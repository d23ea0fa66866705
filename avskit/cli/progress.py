"""Progress of ``avskit search``'s episodes (:class:`avskit.runtime.progress.Progress`)."""
from __future__ import annotations

from contextlib import contextmanager

from avskit.runtime.progress import Progress


@contextmanager
def episode_progress(total: int, label: str = "episodes"):
    """Yield ``advance(success: bool)``; shows done/total, rate, ETA and the running SR."""
    done = {"n": 0, "ok": 0}

    def sr() -> str:
        return f"SR {done['ok'] / done['n']:.2f}" if done["n"] else ""

    with Progress(label, total, extra=sr, unit="ep/s") as progress:
        def advance(success: bool) -> None:
            done["n"] += 1
            done["ok"] += int(success)
            progress.advance()

        yield advance
