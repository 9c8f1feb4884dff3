"""``cmpdb jobs list|show|watch|cancel|resume``: the learning jobs of a service, and
``submit``, which ``learn --cmp`` and ``expand`` create their job with.

``watch`` follows the job's Server-Sent Events: a progress bar of its executions with the
latest e_p (eq. 14) and mean error, then one summary line.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table
from rich.text import Text

from server.cli.output import print_table
from server.cli.remote.client import connect, console, errors, print_json
from server.cli.remote.options import ApiKeyOpt, JsonOpt, UrlOpt

if TYPE_CHECKING:
    from server.api.schemas.jobs import JobPublic, JobStatusName
    from server.client import CmpdbClient

JobIdArg = Annotated[int, typer.Argument(help="The job's id.")]
#: What the service's learner allows per query when a job names no max_iterations.
_DEFAULT_MAX_ITERATIONS = 15


def _last_e_p(job: JobPublic) -> str:
    return f"{job.e_p[-1]:.5f}" if job.e_p else ""


def list_jobs(
    status: Annotated[
        str | None, typer.Option(help="Only jobs in this status (e.g. running, failed).")
    ] = None,
    limit: Annotated[int | None, typer.Option(help="Page size (the service's default).")] = None,
    offset: Annotated[int | None, typer.Option(help="Jobs to skip (paging).")] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """One page of jobs."""
    job_status: JobStatusName | None = status  # type: ignore[assignment]  # the service checks
    with connect(url, api_key) as client:
        page = client.list_jobs(status=job_status, limit=limit, offset=offset)
    if as_json:
        return print_json(page)
    table = Table("id", "type", "status", "executions", "last e_p (m)", "CMPs", "created")
    for job in page.data:
        cmps = " ".join(str(i) for i in job.result_cmp_ids)
        created = job.created_at.isoformat(timespec="seconds")
        cells = (job.id, job.type, job.status, job.iterations_done, _last_e_p(job), cmps, created)
        table.add_row(*(Text(str(cell)) for cell in cells))
    print_table(console, table)
    console.print(f"{len(page.data)} of {page.count} jobs")
    return None


def show(
    job_id: JobIdArg, url: UrlOpt = None, api_key: ApiKeyOpt = None, as_json: JsonOpt = False
) -> None:
    """One job: status, executions, e_p, resulting CMPs and, for expand jobs, each query."""
    with connect(url, api_key) as client:
        job = client.get_job(job_id)
    if as_json:
        return print_json(job)
    console.print(Text(_summary(job)))
    if job.query_results:
        table = Table("query", "outcome", "CMP", "iterations", "final mean (mm)", "reason")
        for q in job.query_results:
            final = "" if q.final_mean_error_m is None else f"{q.final_mean_error_m * 1e3:.3f}"
            cells = (q.index, q.outcome, q.cmp_id or "", q.iterations, final, q.reason or "")
            table.add_row(*(Text(str(cell)) for cell in cells))
        print_table(console, table)
    return None


def _summary(job: JobPublic) -> str:
    line = f"job {job.id} ({job.type}) {job.status}: {job.iterations_done} executions"
    if job.e_p:
        line += f", last e_p {job.e_p[-1]:.5f} m"
    if job.result_cmp_ids:
        line += ", CMPs " + " ".join(str(i) for i in job.result_cmp_ids)
    if job.failure_reason:
        line += f"; {job.failure_reason}"
    return line


def watch(
    job_id: JobIdArg, url: UrlOpt = None, api_key: ApiKeyOpt = None, as_json: JsonOpt = False
) -> None:
    """Follow a job live (its event stream) until it ends; exit 1 unless it succeeded."""
    with connect(url, api_key) as client:
        watch_job(client, job_id, as_json=as_json)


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
    body.update({key: value for key, value in options.items() if value is not None})
    with connect(url, api_key) as client:
        accepted = client.create_job(body)
        if as_json and not watch:
            return print_json(accepted)
        (errors if as_json else console).print(f"job {accepted.id} {accepted.status}")
        if watch:
            watch_job(client, accepted.id, as_json=as_json)
    return None


def watch_job(client: CmpdbClient, job_id: int, *, as_json: bool = False) -> None:
    """Show the job's executions as they come, then its summary (the job with ``as_json``);
    exit status 1 unless the job succeeded."""
    from server.client import IterationEvent, StatusEvent

    job = client.get_job(job_id)
    columns = (
        SpinnerColumn(),
        TextColumn("job {task.fields[job]} {task.fields[status]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )
    # With --json the bar goes to stderr: stdout stays one JSON document.
    with Progress(*columns, console=errors if as_json else console) as progress:
        task = progress.add_task(
            "executions", total=_planned(job), job=job_id, status=job.status, info=""
        )
        done = 0
        for event in client.iter_events(job_id):
            if isinstance(event, IterationEvent):
                done += 1
                info = (
                    f"query {event.query_index} it {event.query_iteration}: "
                    f"e_p {event.e_p:.5f} m, mean {event.mean_error_m * 1e3:.3f} mm"
                )
                progress.update(task, completed=done, info=info)
            elif isinstance(event, StatusEvent):
                progress.update(task, status=event.status)
                if event.final:
                    progress.update(task, total=done)  # the bar ends full: no more executions
    job = client.get_job(job_id)
    if as_json:
        print_json(job)
    else:
        style = "green" if job.status == "succeeded" else "red"
        console.print(Text(_summary(job), style=style))
    if job.status != "succeeded":
        raise typer.Exit(1)


def _planned(job: JobPublic) -> int:
    """Executions at most (learning ones plus the check of each query): the bar's length."""
    limit = int(job.params.get("max_iterations") or _DEFAULT_MAX_ITERATIONS)
    return (limit + 1) * max(1, len(job.params.get("queries") or [None]))


def cancel(job_id: JobIdArg, url: UrlOpt = None, api_key: ApiKeyOpt = None) -> None:
    """Cancel a job: a queued one at once, a running one within one execution."""
    with connect(url, api_key) as client:
        accepted = client.cancel_job(job_id)
    console.print(f"job {accepted.id} {accepted.status}")


def resume(
    job_id: JobIdArg,
    watch: Annotated[bool, typer.Option("--watch", help="Follow the job until it ends.")] = False,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
) -> None:
    """Continue an interrupted job from its last stored TP."""
    with connect(url, api_key) as client:
        accepted = client.resume_job(job_id)
        console.print(f"job {accepted.id} {accepted.status}")
        if watch:
            watch_job(client, job_id)
