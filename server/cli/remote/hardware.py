"""``cmpdb jobs create-hardware CMP_ID``: a hardware job (issue 24), which waits until a
robot client claims it (``cmpdb robot-client --job ID``, or POST /jobs/{id}/claim)."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

import typer

from server.cli.remote.jobs import submit
from server.cli.remote.options import ApiKeyOpt, ECOpt, JsonOpt, MaxIterationsOpt, UrlOpt


# Enums, not free strings: typer refuses a misspelt value before anything is sent, naming
# the values it takes (the service would refuse it too, but only after a round trip).
class Init(StrEnum):
    zero = "zero"
    current = "current"


class Mode(StrEnum):
    on_robot = "on_robot"
    between_executions = "between_executions"


def create_hardware(
    cmp_id: Annotated[int, typer.Argument(min=1, help="The CMP to learn on the robot.")],
    init: Annotated[
        Init, typer.Option(help="TP to start from: zero, or current (the CMP's, e.g. simulated).")
    ] = Init.zero,
    mode: Annotated[
        Mode,
        typer.Option(
            help="on_robot (the paper's: the robot learns every step) or between_executions "
            "(the robot plays the TP, the service learns from each log; a deviation)."
        ),
    ] = Mode.on_robot,
    e_c: ECOpt = None,
    max_iterations: MaxIterationsOpt = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Create a hardware job of a CMP; it waits for a robot client to claim it."""
    body = {"type": "hardware", "cmp_id": cmp_id, "init": init.value, "mode": mode.value}
    options = {"e_c": e_c, "max_iterations": max_iterations}
    submit(body, options, watch=False, url=url, api_key=api_key, as_json=as_json)
