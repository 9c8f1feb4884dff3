"""How a local command ends on bad input: its message and exit status 2, no traceback."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec

import typer
from rich.console import Console

from server.learning.errors import CmpError

P = ParamSpec("P")
console = Console()


def friendly(command: Callable[P, None]) -> Callable[P, None]:
    """Bad input or a missing model ends the command with its message, not a traceback."""

    @functools.wraps(command)
    def run(*args: P.args, **kwargs: P.kwargs) -> None:
        try:
            command(*args, **kwargs)
        except CmpError as exc:
            console.print(f"[red]error:[/red] {exc}")
            raise typer.Exit(code=2) from None

    return run
