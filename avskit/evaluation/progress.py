"""The progress display of a running evaluation: done/total, rate, ETA and the running SR
per method (:class:`avskit.runtime.progress.Progress`: a bar on a terminal, plain lines in
a log)."""
from __future__ import annotations

from avskit.runtime.progress import Progress


class eval_progress:
    """``with eval_progress(total, methods) as advance: advance(method, success)``."""

    def __init__(self, total: int, methods: list[str], enabled: bool = True) -> None:
        self.n = {m: 0 for m in methods}
        self.ok = {m: 0 for m in methods}
        self.progress = Progress("episodes", total, extra=self.running_sr, unit="ep/s", enabled=enabled, quiet_s=0)

    def running_sr(self) -> str:
        done = [m for m in self.n if self.n[m]]
        return ("running SR " + " ".join(f"{m} {self.ok[m] / self.n[m]:.2f}" for m in done)) if done else ""

    def __enter__(self):
        self.progress.__enter__()
        return self.advance

    def advance(self, method: str, success: bool) -> None:
        self.n[method] = self.n.get(method, 0) + 1
        self.ok[method] = self.ok.get(method, 0) + int(success)
        self.progress.advance()

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)
