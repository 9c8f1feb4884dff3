"""``cmpdb generalize``: a service's GPR estimate at a query (eq. 15-16)."""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.markup import escape

from server.cli.remote.client import connect, console, print_json
from server.cli.remote.options import ApiKeyOpt, JsonOpt, UrlOpt
from server.cli.remote.queries import parse_query


def generalize(
    robot: Annotated[str, typer.Option(help="Robot whose learned CMPs are generalized.")],
    query: Annotated[str, typer.Option(help="The query c, comma-separated, e.g. 0.13,0.05.")],
    query_space: Annotated[
        str | None, typer.Option(help="Space to generalize over (default: the service's choice).")
    ] = None,
    persist: Annotated[bool, typer.Option(help="Store the estimate as an untrained CMP.")] = False,
    name: Annotated[str | None, typer.Option(help="Name of the stored CMP (--persist).")] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """GPR estimate of DMP and TP at a query from the learned CMPs (eq. 15-16)."""
    body: dict[str, Any] = {"robot": robot, "query": parse_query(query), "persist": persist}
    if query_space is not None:
        body["query_space"] = query_space
    if name is not None:
        body["name"] = name
    with connect(url, api_key) as client:
        reply = client.generalize(body)
    if as_json:
        return print_json(reply)
    console.print(
        f"{escape(reply.robot)} {escape(reply.query_space)} at {reply.query}: estimate from "
        f"{reply.n_examples} learned CMPs, std {reply.std_scalar:.3f} (0: learned, 1: prior)"
    )
    if reply.id is not None:
        console.print(f"stored as CMP {reply.id}")
    return None
