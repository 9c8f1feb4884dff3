"""``cmpdb expand``: queue an expand job on a service (the paper's database expansion)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from server.cli.remote.jobs import submit
from server.cli.remote.options import (
    ApiKeyOpt,
    ECOpt,
    FreeSpaceOpt,
    GainFloorOpt,
    JsonOpt,
    QueriesOpt,
    UrlOpt,
    WatchOpt,
)
from server.cli.remote.queries import read_queries


def expand(
    robot: Annotated[str, typer.Option(help="Robot to expand the database of.")],
    query: QueriesOpt = None,
    queries_file: Annotated[
        Path | None, typer.Option(help="JSON file of queries, e.g. [[0.1, 0], [0, 0.1]].")
    ] = None,
    e_c: ECOpt = None,
    max_iterations: Annotated[
        int | None, typer.Option(help="Learning iterations per query (default 15).")
    ] = None,
    engine: Annotated[str | None, typer.Option(help="exact (default) or reference.")] = None,
    batch_size: Annotated[
        int | None,
        typer.Option(
            help="Queries learned side by side per round (default 1: the paper's sequential "
            "expansion; above 1 a round's queries do not see each other's CMPs)."
        ),
    ] = None,
    free_space_only: FreeSpaceOpt = False,
    gain_floor: GainFloorOpt = False,
    watch: WatchOpt = False,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Queue an expand job: each query is estimated by GPR, then learned unless good enough."""
    body: dict[str, Any] = {"type": "expand", "robot": robot}
    body["queries"] = read_queries(query, queries_file)
    options = {"e_c": e_c, "max_iterations": max_iterations, "engine": engine}
    options["batch_size"] = batch_size
    options["learn_in_contact"] = False if free_space_only else None
    options["gain_floor"] = True if gain_floor else None
    submit(body, options, watch=watch, url=url, api_key=api_key, as_json=as_json)
