"""Progress bars (rich, on stderr) for long work; quiet when SAFEGIL_QUIET=1 (tests)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator


def _stderr():
    """Progress goes to stderr: stdout stays the command's result, fit for pipes and files."""
    from rich.console import Console

    return Console(stderr=True)


@contextlib.contextmanager
def progress_bar(description: str, total: int | None, unit: str = "") -> Iterator[Callable[[int], None]]:
    """Yield ``advance(n)``. ``total=None`` shows a spinner for work of unknown length."""
    if os.environ.get("SAFEGIL_QUIET") == "1":
        yield lambda n=1: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn(unit), TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*columns, transient=False, console=_stderr()) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)
        if total is None:
            progress.update(task, total=1, completed=1)


class _Counts:
    def __init__(self, update) -> None:
        self.frames = 0
        self.episodes = 0
        self.collisions = 0
        self.workers = ""  # ", N workers alive" on a Ray cluster
        self._update = update

    def step(self, frames: int) -> None:
        self.frames += frames
        self._update(self)

    def alive(self, workers: int) -> None:
        self.workers = f", {workers} workers alive"
        self._update(self)

    def finish(self, termination: str) -> None:
        self.episodes += 1
        self.collisions += termination == "collision"
        self._update(self)


@contextlib.contextmanager
def collection_progress(description: str, episodes: int) -> Iterator[_Counts]:
    """A bar over episodes that also shows frames and collisions so far (and live workers on a Ray cluster)."""
    if os.environ.get("SAFEGIL_QUIET") == "1":
        yield _Counts(lambda counts: None)
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("episodes"),
               TextColumn("{task.fields[frames]:,} frames, {task.fields[collisions]} collisions{task.fields[workers]}"),
               TimeElapsedColumn()]
    with Progress(*columns, console=_stderr()) as progress:
        task = progress.add_task(description, total=episodes, frames=0, collisions=0, workers="")
        yield _Counts(lambda c: progress.update(task, completed=c.episodes, frames=c.frames, collisions=c.collisions,
                                                workers=c.workers))
