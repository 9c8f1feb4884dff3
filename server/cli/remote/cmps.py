"""``cmpdb cmps list|show|export|import|delete``: the CMPs stored by a service."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from server.cli.output import print_table
from server.cli.remote.client import connect, console, fail, print_json
from server.cli.remote.options import ApiKeyOpt, JsonOpt, UrlOpt

if TYPE_CHECKING:
    from server.api.schemas.cmps import CmpPublic, CmpStatusName

CmpIdArg = Annotated[int, typer.Argument(help="The CMP's id.")]


def _mm(value_m: float | None) -> str:
    return "" if value_m is None else f"{value_m * 1e3:.3f}"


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
