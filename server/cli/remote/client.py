"""What every remote command does with the service: connect through ``server.client``, end
the service's errors with their message and exit status 1, print a reply as JSON.

The client is imported inside ``connect``: ``cmpdb --help`` stays quick.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, NoReturn

import typer
from rich.console import Console
from rich.markup import escape

if TYPE_CHECKING:
    from pydantic import BaseModel

    from server.client import CmpdbClient

console = Console()
errors = Console(stderr=True)


def fail(message: str) -> NoReturn:
    """End the command: ``error: message`` in red on stderr, exit status 1."""
    errors.print(f"[red]error:[/red] {escape(message)}")
    raise typer.Exit(1)


@contextmanager
def connect(url: str | None, api_key: str | None) -> Iterator[CmpdbClient]:
    """A client of the service at ``url``; its errors end the command with their message."""
    from server.client import CmpdbClient, CmpdbError, ConnectionFailed, Invalid
    from server.client.base import DEFAULT_BASE_URL

    url = url or DEFAULT_BASE_URL
    try:
        client = CmpdbClient(url, api_key=api_key)
    except ValueError as exc:
        fail(str(exc))
    try:
        with client:
            yield client
    except ConnectionFailed as exc:
        fail(f"could not reach {url}: {exc.detail}")
    except Invalid as exc:
        if not exc.errors:
            fail(exc.detail)
        # the detail joins the same fields on one line: list them once, one per line
        fail("refused:" + "".join(f"\n  {e.field or '(body)'}: {e.detail}" for e in exc.errors))
    except CmpdbError as exc:
        fail(exc.detail if exc.status is None else f"{exc.detail} ({exc.status} {exc.title})")


def print_json(model: BaseModel) -> None:
    typer.echo(model.model_dump_json(indent=2, by_alias=True))
