"""``cmpdb cmps create|list|show|export|import|delete``: the CMPs stored by a service."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from server.cli.output import data_row, print_table
from server.cli.remote.client import connect, console, fail, print_json
from server.cli.remote.options import ApiKeyOpt, JsonOpt, UrlOpt
from server.cli.remote.queries import parse_query

if TYPE_CHECKING:
    from server.api.schemas.cmps import CmpPublic, CmpStatusName, FitModel

CmpIdArg = Annotated[int, typer.Argument(help="The CMP's id.")]


def _mm(value_m: float | None) -> str:
    return "" if value_m is None else f"{value_m * 1e3:.3f}"


def create(
    robot: Annotated[str, typer.Option(help="Robot the demonstrations were recorded on.")],
    name: Annotated[str, typer.Option(help="Name of the new CMP.")],
    query: Annotated[str, typer.Option(help="The query c, comma-separated, e.g. 0.1,0.")],
    demo: Annotated[
        list[Path],
        typer.Option(
            help="A recorded demonstration (repeatable; all are fitted as one DMP): CSV with "
            "a header t,x,y,z (s, m), NPY (n x 4), NPZ (t and positions) or JSON."
        ),
    ],
    query_space: Annotated[
        str | None, typer.Option(help="Meaning of the query (default: the service's, custom).")
    ] = None,
    units: Annotated[str, typer.Option(help="Unit of the positions in the files: m or mm.")] = "m",
    smoothing: Annotated[
        str | None,
        typer.Option(
            help="auto (default: fit the positions, robust to noise), none (the classic fit) "
            "or a smoothing window in seconds."
        ),
    ] = None,
    n_basis: Annotated[
        int | None, typer.Option(help="DMP basis functions N (default: the service's, 30).")
    ] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Store a CMP fitted to recorded demonstrations; every file is checked before sending."""
    from server.client.recordings import UNITS, RecordingError, cmp_body, read_sourced

    if units not in UNITS:
        fail(f"--units {units!r}: use m or mm")
    c = parse_query(query)
    try:
        sourced = read_sourced(demo, units=units)
    except RecordingError as exc:
        fail("nothing was sent:\n" + "\n".join(f"  {problem}" for problem in exc.problems))
    demonstrations = [demonstration for _path, demonstration in sourced]
    options = {"query_space": query_space, "smoothing": _smoothing(smoothing), "n_basis": n_basis}
    with connect(url, api_key) as client:
        cmp = client.create_cmp(cmp_body(robot, name, c, demonstrations, **options))
    if as_json:
        return print_json(cmp)
    console.print(f"created CMP {cmp.id} ({cmp.name!r})", markup=False)
    if cmp.fit is not None:
        console.print(_fit_summary(cmp.fit), markup=False)
        files = [str(path) for path, _demonstration in sourced]
        print_table(console, _spread_table(cmp.fit, files))
    return None


def _smoothing(text: str | None) -> str | float | None:
    if text is None or text in ("auto", "none"):
        return text
    try:
        return float(text)
    except ValueError:
        fail(f"--smoothing {text!r}: use auto, none or a window in seconds, e.g. 0.05")


def _fit_summary(fit: FitModel) -> str:
    """The fit report's residual and the noise it assumed, in mm."""
    return (
        f"fit {fit.smoothing}, {fit.n_demonstrations} demonstration(s), {fit.n_samples} "
        f"samples: residual rms {_mm(fit.residual_rms_m)} mm (max {_mm(fit.residual_max_m)}), "
        f"noise {_mm(fit.noise_rms_m)} mm rms"
    )


def _spread_table(fit: FitModel, files: list[str]) -> Table:
    """Each demonstration's distance from the fitted path: large when they disagree."""
    table = Table("demonstration", "file", "duration (s)", "spread mean (mm)", "spread max (mm)")
    rows = zip(files, fit.durations_s, fit.spread_mean_m, fit.spread_max_m, strict=True)
    for i, (file, duration_s, mean_m, max_m) in enumerate(rows, start=1):
        data_row(table, i, file, f"{duration_s:.3f}", _mm(mean_m), _mm(max_m))
    return table


def list_cmps(
    robot: Annotated[str | None, typer.Option(help="Only this robot's CMPs.")] = None,
    status: Annotated[str | None, typer.Option(help="Only untrained or learned ones.")] = None,
    query_space: Annotated[str | None, typer.Option(help="Only this query space.")] = None,
    limit: Annotated[int | None, typer.Option(help="Page size (the service's default).")] = None,
    offset: Annotated[int | None, typer.Option(help="CMPs to skip (paging).")] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """One page of CMPs, ordered by id."""
    cmp_status: CmpStatusName | None = status  # type: ignore[assignment]  # the service checks
    with connect(url, api_key) as client:
        page = client.list_cmps(
            robot=robot, status=cmp_status, query_space=query_space, limit=limit, offset=offset
        )
    if as_json:
        return print_json(page)
    table = Table("id", "robot", "name", "space", "query", "status", "v", "mean error (mm)")
    for cmp in page.data:
        query = ", ".join(f"{v:g}" for v in cmp.query)
        cells = (cmp.id, cmp.robot, cmp.name, cmp.query_space, query, cmp.status, cmp.version)
        table.add_row(*(Text(str(cell)) for cell in cells), _mm(cmp.mean_error_m))
    print_table(console, table)
    console.print(f"{len(page.data)} of {page.count} CMPs")
    return None


def show(
    cmp_id: CmpIdArg, url: UrlOpt = None, api_key: ApiKeyOpt = None, as_json: JsonOpt = False
) -> None:
    """One CMP: its query, status, errors and shapes (all of it with --json)."""
    with connect(url, api_key) as client:
        cmp = client.get_cmp(cmp_id)
    if as_json:
        return print_json(cmp)
    _describe(cmp)
    return None


def _describe(cmp: CmpPublic) -> None:
    table = Table(show_header=False, box=None)
    rows = {
        "id": cmp.id,
        "robot": cmp.robot,
        "name": cmp.name,
        "query": f"{cmp.query_space} {cmp.query}",
        "status": f"{cmp.status} ({cmp.provenance}), version {cmp.version}",
        "DMP": f"w {len(cmp.dmp.w)}x{len(cmp.dmp.w[0]) if cmp.dmp.w else 0}, tau {cmp.dmp.tau_s} s",
        "TP": "none" if cmp.tp is None else f"w {len(cmp.tp.w)}x{len(cmp.tp.w[0])}",
        "fit": "" if cmp.fit is None else _fit_summary(cmp.fit).removeprefix("fit "),
        "e_p (m)": "" if cmp.e_p is None else f"{cmp.e_p:.5f}",
        "mean error (mm)": _mm(cmp.mean_error_m),
        "source job": "" if cmp.source_job_id is None else cmp.source_job_id,
        "updated": cmp.updated_at.isoformat(timespec="seconds"),
    }
    for key, value in rows.items():
        table.add_row(key, Text(str(value)))
    print_table(console, table)


def export(
    cmp_id: CmpIdArg,
    out: Annotated[Path | None, typer.Option(help="File to write (default: stdout).")] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
) -> None:
    """The CMP in the exchange format (JSON), for `cmps import` on any service."""
    with connect(url, api_key) as client:
        exported = client.export_cmp(cmp_id)
    text = exported.model_dump_json(indent=2) + "\n"
    if out is None:
        typer.echo(text, nl=False)
        return
    try:
        out.write_text(text)
    except OSError as exc:
        fail(f"cannot write {out}: {exc}")
    console.print(f"wrote {escape(str(out))}")


def import_cmp(
    file: Annotated[Path, typer.Argument(help="A JSON file written by `cmps export`.")],
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Store an exported CMP as a new one (new id, version 1, provenance imported)."""
    try:
        body = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        fail(f"{file}: {exc}")
    if not isinstance(body, dict):
        fail(f"{file}: expected a JSON object (the export format)")
    with connect(url, api_key) as client:
        cmp = client.import_cmp(body)
    if as_json:
        return print_json(cmp)
    console.print(f"imported as CMP {cmp.id} ({cmp.name!r}, {cmp.status})", markup=False)
    return None


def delete(
    cmp_id: CmpIdArg,
    version: Annotated[
        int | None, typer.Option(help="Delete only if the CMP is still at this version.")
    ] = None,
    url: UrlOpt = None,
    api_key: ApiKeyOpt = None,
) -> None:
    """Delete a CMP (admin key)."""
    with connect(url, api_key) as client:
        client.delete_cmp(cmp_id, version=version)
    console.print(f"CMP {cmp_id} deleted")
