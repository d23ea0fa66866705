"""A rich progress bar on stderr (off when stderr is not a terminal)."""
from __future__ import annotations

from contextlib import contextmanager


@contextmanager
def episode_progress(total: int, console, label: str = "episodes"):
    """Yield ``advance(success: bool)``; shows done/total, rate, ETA and running SR."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    done = {"n": 0, "ok": 0}
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("{task.fields[rate]}"), TextColumn("SR {task.fields[sr]}"),
                        TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                        disable=not console.is_terminal, transient=False)
    with progress:
        task = progress.add_task(label, total=total, sr="–", rate="")

        def advance(success: bool) -> None:
            done["n"] += 1
            done["ok"] += int(success)
            elapsed = progress.tasks[task].elapsed or 1e-9
            progress.update(task, advance=1, sr=f"{done['ok'] / done['n']:.2f}",
                            rate=f"{done['n'] / elapsed:.1f} ep/s")

        yield advance
