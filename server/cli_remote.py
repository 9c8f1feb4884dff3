"""Remote commands on a running service, through ``server.client``: ``cmpdb robots``,
``generalize``, ``expand`` and ``learn --cmp`` (``cmps`` and ``jobs``: their own modules).

Each takes ``--url`` and ``--api-key`` (or CMPDB_URL, CMPDB_API_KEY) and ends an error of the
service with its message and exit status 1. The client is imported inside the commands:
``cmpdb --help`` stays quick.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

if TYPE_CHECKING:
    from pydantic import BaseModel

    from server.client import CmpdbClient

console = Console()
errors = Console(stderr=True)

UrlOpt = Annotated[
    str | None,
    typer.Option(
        "--url", envvar="CMPDB_URL", help="Root URL of the service (default http://127.0.0.1:8000)."
    ),
]
ApiKeyOpt = Annotated[
    str | None,
    typer.Option("--api-key", envvar="CMPDB_API_KEY", help="API key, sent as a Bearer token."),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the reply as JSON (for scripts).")]
QueriesOpt = Annotated[
    list[str] | None,
    typer.Option("--query", help="A query c as comma-separated numbers, e.g. 0.1,0 (repeatable)."),
]
ECOpt = Annotated[
    float | None, typer.Option("--e-c", help="e_c of eq. 14: threshold on e_p, summed error (m).")
]
WatchOpt = Annotated[
    bool, typer.Option("--watch", help="Follow the job live until it ends (see `jobs watch`).")
]
FreeSpaceOpt = Annotated[
    bool,
    typer.Option(
        help="Learn each execution only until its first contact with the scene (the opt-in "
        "learn_in_contact false; default: the paper's, learning on every step)."
    ),
]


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


def parse_query(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        fail(f"--query {text!r}: expected comma-separated numbers, e.g. 0.1,0")
    if not all(math.isfinite(v) for v in values):
        fail(f"--query {text!r}: every number must be finite (no nan or inf)")
    return values


def read_queries(queries: list[str] | None, queries_file: Path | None) -> list[list[float]]:
    """The queries of ``--query`` options, then those of a JSON file (a list of lists)."""
    parsed = [parse_query(text) for text in queries or ()]
    if queries_file is not None:
        try:
            loaded = json.loads(queries_file.read_text())
        except (OSError, ValueError) as exc:
            fail(f"{queries_file}: {exc}")
        ok = isinstance(loaded, list) and all(isinstance(row, list) for row in loaded)
        if not ok:
            fail(f"{queries_file}: expected a JSON list of queries, e.g. [[0.1, 0], [0, 0.1]]")
        for i, row in enumerate(loaded):
            numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            if not numbers or not all(math.isfinite(v) for v in row):
                fail(f"{queries_file}: query {i} {row!r}: expected finite numbers")
        parsed.extend(loaded)
    if not parsed:
        fail("give at least one --query (or --queries-file)")
    return parsed


def robots(url: UrlOpt = None, api_key: ApiKeyOpt = None, as_json: JsonOpt = False) -> None:
    """The robots the service can simulate, with their gain presets."""
    with connect(url, api_key) as client:
        reply = client.list_robots()
    if as_json:
        return print_json(reply)
    table = Table("name", "dof", "joints", "timestep (s)", "K_p by preset (N/m)")
    for robot in reply.data:
        gains = ", ".join(f"{k} {g.kp_n_per_m:g}" for k, g in robot.default_gains.items())
        table.add_row(
            robot.name, str(robot.dof), " ".join(robot.joint_names), f"{robot.timestep:g}", gains
        )
    console.print(table)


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
    submit(body, options, watch=watch, url=url, api_key=api_key, as_json=as_json)


def submit(
    body: dict[str, Any],
    options: Mapping[str, object],
    *,
    watch: bool,
    url: str | None,
    api_key: str | None,
    as_json: bool,
) -> None:
    """Create the job of ``body`` plus the ``options`` given; print its id, or watch it."""
    from server.cli_remote_jobs import watch_job

    body.update({key: value for key, value in options.items() if value is not None})
    with connect(url, api_key) as client:
        accepted = client.create_job(body)
        if as_json and not watch:
            return print_json(accepted)
        (errors if as_json else console).print(f"job {accepted.id} {accepted.status}")
        if watch:
            watch_job(client, accepted.id, as_json=as_json)
    return None


def register(app: typer.Typer) -> None:
    """Add the remote commands; ``learn`` replaces the local one (it runs it without --cmp)."""
    from server.cli_remote_cmps import cmps_app
    from server.cli_remote_jobs import jobs_app
    from server.cli_remote_learn import learn

    app.registered_commands[:] = [c for c in app.registered_commands if c.name != "learn"]
    app.command("learn")(learn)
    app.command("robots")(robots)
    app.command("generalize")(generalize)
    app.command("expand")(expand)
    app.add_typer(cmps_app, name="cmps")
    app.add_typer(jobs_app, name="jobs")
