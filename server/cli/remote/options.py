"""The options that the remote commands share. Annotated types only: this module imports no
other CLI module, so that any command module can take them."""

from __future__ import annotations

from typing import Annotated

import typer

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
MaxIterationsOpt = Annotated[
    int | None,
    typer.Option(min=1, max=100, help="Executions at most, the checks included (default 15)."),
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
GainFloorOpt = Annotated[
    bool,
    typer.Option(
        help="Floor each basis's eq. 10 gain over an execution at K_p / alpha_t (the opt-in "
        "gain_floor true, a deviation: small reaches held by joint friction converge; default: "
        "the paper's eq. 10-11 as written)."
    ),
]
