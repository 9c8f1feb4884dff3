"""``cmpdb learn``: locally (a minimum-jerk reach, ``server.cli.local.learn``) or, with
``--cmp ID``, as a learn job of a service (``server.cli.remote.learn``). One command, as the
issue names it: the options of the other mode are refused, not ignored."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from server.cli.local.errors import friendly
from server.cli.local.learn import learn_reach
from server.cli.remote.client import fail
from server.cli.remote.learn import learn_job
from server.cli.remote.options import (
    ApiKeyOpt,
    ECOpt,
    FreeSpaceOpt,
    GainFloorOpt,
    JsonOpt,
    MaxIterationsOpt,
    UrlOpt,
    WatchOpt,
)

_LOCAL_ONLY = ("robot", "offset", "duration", "mean_error_mm")
_REMOTE_ONLY = ("init", "e_c", "free_space_only", "gain_floor", "watch", "as_json")


def learn(
    cmp: Annotated[
        int | None, typer.Option(help="Learn this CMP of the service as a job (else: locally).")
    ] = None,
    init: Annotated[
        str | None, typer.Option(help="--cmp: TP to start from: zero, generalized or current.")
    ] = None,
    e_c: ECOpt = None,
    free_space_only: FreeSpaceOpt = False,
    gain_floor: GainFloorOpt = False,
    watch: WatchOpt = False,
    robot: Annotated[str | None, typer.Option(help="Local: robot (default coman_arm).")] = None,
    offset: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="Local: goal offset DX DY DZ (m) from home (default 0.14 0 0)."),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(
            min=0.1, max=60.0, help="Local: movement duration tau (s), 0.1-60 (default 1)."
        ),
    ] = None,
    mean_error_mm: Annotated[
        float | None,
        typer.Option(min=1e-6, help="Local: e_c as a mean error (mm), > 0 (default 1)."),
    ] = None,
    engine: Annotated[str | None, typer.Option(help="exact (default) or reference.")] = None,
    max_iterations: MaxIterationsOpt = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Learn a TP: of a minimum-jerk reach here, or with --cmp of a stored CMP, as a job."""
    given = {
        key: value for key, value in locals().items() if value is not None and value is not False
    }
    if cmp is None:
        stray = [name for name in _REMOTE_ONLY if name in given]
        if stray:
            fail(f"{_flags(stray)} need --cmp (a job of the service)")
        local: dict[str, Any] = {
            "robot": robot,
            "offset_m": offset,
            "engine": engine,
            "duration_s": duration,
            "mean_error_mm": mean_error_mm,
            "max_iterations": max_iterations,
        }  # those left out: learn_reach's defaults
        return friendly(learn_reach)(**{k: v for k, v in local.items() if v is not None})
    stray = [name for name in _LOCAL_ONLY if name in given]
    if stray:
        fail(f"{_flags(stray)} are for a local learn; a job learns the stored CMP's movement")
    learn_job(
        cmp,
        init=init,
        e_c=e_c,
        max_iterations=max_iterations,
        engine=engine,
        free_space_only=free_space_only,
        gain_floor=gain_floor,
        watch=watch,
        url=url,
        api_key=api_key,
        as_json=as_json,
    )
    return None


def _flags(names: list[str]) -> str:
    return ", ".join("--json" if n == "as_json" else "--" + n.replace("_", "-") for n in names)
