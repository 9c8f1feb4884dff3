"""``cmpdb robot-client``: a hardware stand-in that learns a hardware job's CMP over HTTP.

In its own process: a MuJoCo arm of the job's robot with a mismatch the service does not
know (``--payload-kg`` at the hand, joint friction times ``--friction-scale``), driven by
``cmpdb.runtime``; it claims the job and runs executions until the job ends.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from server.cli.remote.client import connect, console
from server.cli.remote.options import ApiKeyOpt, UrlOpt


def robot_client(
    job: Annotated[int, typer.Option("--job", help="The hardware job to claim.")],
    payload_kg: Annotated[
        float,
        typer.Option(min=0.0, max=50.0, help="Payload at the hand the service does not know [kg]."),
    ] = 0.0,
    friction_scale: Annotated[
        float,
        typer.Option(min=0.0, max=100.0, help="Joint friction and damping times this factor."),
    ] = 1.0,
    name: Annotated[str, typer.Option(help="The client's name in the job's record.")] = "stand-in",
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
) -> None:
    """Run a hardware job's executions on a simulated arm with an unknown mismatch."""
    from cmpdb.robot_client import run_robot_client

    def show(result: Any) -> None:
        e_p = "" if result.e_p is None else f"e_p {result.e_p:.4f} m"
        console.print(f"execution {result.sequence}: {e_p} -> {result.status}")

    with connect(url, api_key) as client:
        last = run_robot_client(
            client,
            job,
            payload_kg=payload_kg,
            friction_scale=friction_scale,
            name=name,
            on_result=show,
        )
        final = client.get_job(job)
    reason = f" ({final.failure_reason})" if final.failure_reason else ""
    console.print(f"job {job}: {final.status}{reason} after {len(final.e_p)} executions")
    if last is not None and final.status not in ("succeeded",):
        raise typer.Exit(1)
