"""A live line for the long local commands (``cmpdb reproduce *``): a spinner, the
executions so far with the latest e_p, the elapsed time, then one summary line."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

if TYPE_CHECKING:
    from server.learning.learner import IterationLog

#: Takes the ``iter_callback`` arguments of the protocols: (query, iteration, log), or
#: (tag, query, iteration, log) for run_expand's phases.
OnIteration = Callable[..., None]


@contextmanager
def executions(console: Console, description: str) -> Iterator[OnIteration]:
    """Yields the callback to hand to a protocol as ``iter_callback`` (or none, for a
    protocol without one: the spinner and the clock run all the same)."""
    columns = (
        SpinnerColumn(),
        TextColumn("{task.description}"),
        TextColumn("{task.completed:.0f} executions"),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )
    start = time.monotonic()
    count = 0
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task(description, total=None, info="")

        def on_iteration(*args: object) -> None:
            nonlocal count
            log: IterationLog = args[-1]  # type: ignore[assignment]
            tag = f"{args[0]} " if len(args) == 4 else ""
            count += 1
            info = f"{tag}e_p {log.e_p:.4f} m, mean {log.mean_error_m * 1e3:.3f} mm"
            progress.update(task, advance=1, info=info)

        yield on_iteration
    done = f"{count} executions, " if count else ""
    console.print(f"{description}: {done}{time.monotonic() - start:.1f} s")
