"""The progress display of a running evaluation (rich, on stderr, only on a terminal)."""
from __future__ import annotations

import sys

class eval_progress:
    """Rich progress on stderr: done/total, rate, ETA, running SR per method."""

    def __init__(self, total: int, methods: list[str], enabled: bool = True) -> None:
        self.total, self.methods, self.enabled = total, methods, enabled
        self.n = {m: 0 for m in methods}
        self.ok = {m: 0 for m in methods}
        self.progress = None

    def __enter__(self):
        if self.enabled and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)
            from rich.text import Text

            owner = self

            class _Progress(Progress):  # the bar, then one line of running SR per method
                def get_renderables(self):
                    yield self.make_tasks_table(self.tasks)
                    if owner.sr_text:
                        yield Text(owner.sr_text, style="dim")

            self.sr_text = ""
            self.progress = _Progress(TextColumn("[bold]episodes"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                                      TextColumn("ETA"), TimeRemainingColumn(),
                                      console=Console(stderr=True), transient=False)
            self.progress.__enter__()
            self.task = self.progress.add_task("eval", total=self.total, rate="")
        return self.advance

    def advance(self, method: str, success: bool) -> None:
        self.n[method] = self.n.get(method, 0) + 1
        self.ok[method] = self.ok.get(method, 0) + int(success)
        if self.progress is None:
            return
        t = self.progress.tasks[self.task]
        elapsed = t.elapsed or 1e-9
        done = t.completed + 1
        self.sr_text = "running SR  " + "  ".join(f"{m} {self.ok[m] / self.n[m]:.2f}"
                                                  for m in self.n if self.n[m])
        self.progress.update(self.task, advance=1, rate=f"{done / elapsed:.2f} ep/s")

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False
