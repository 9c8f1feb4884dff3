"""What ``cmpdb`` itself adds to its commands: ``--version`` (the app's callback, ``root``),
and ``last_resort``, which app.py wraps around every command as it registers it: an
unexpected error ends with its message instead of a traceback."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Annotated, Any

import click
import typer
from rich.console import Console
from typer.exceptions import TyperException


def _print_version(value: bool) -> None:
    if value:
        from server import __version__

        typer.echo(f"cmpdb {__version__}")
        raise typer.Exit()


def root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """cmpdb: learn, store and generalize Compliant Movement Primitives."""


def last_resort(command: Callable[..., Any]) -> Callable[..., Any]:
    """``error: <type>: <message>`` and exit status 1 (CMPDB_TRACEBACK=1: the traceback)."""

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (typer.Exit, typer.Abort, click.exceptions.Exit, click.exceptions.Abort):
            raise  # an exit status, Ctrl-C
        except (click.ClickException, TyperException):
            raise  # a usage error (typer's own click copy has its own classes): it prints it
        except Exception as exc:
            if os.environ.get("CMPDB_TRACEBACK"):
                raise
            message = f"error: {type(exc).__name__}: {exc}"
            Console(stderr=True).print(message, style="red", markup=False)
            raise typer.Exit(1) from None

    return run
