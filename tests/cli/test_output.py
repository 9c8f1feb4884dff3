"""Tables piped (stdout not a terminal, as under CliRunner): tab-separated rows under one
header line, every cell whole, no box or colour; on a terminal the rich table stays."""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console
from rich.table import Table

from server.cli.output import data_row, print_table
from server.client import CmpdbClient
from tests.cli.conftest import Remote, invoke
from tests.utils import cmp_create_body

#: What rich's default box draws with (heavy head, rounded edges) and an escape sequence.
_DRAWN = ("┃", "│", "━", "─", "╭", "┏", "…", "\x1b[")
#: Unset: a FORCE_COLOR or TTY_COMPATIBLE of the test run would make rich see a terminal.
_NO_TTY_ENV: dict[str, str | None] = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None}
_CMP_COLUMNS = ["id", "robot", "name", "space", "query", "status", "v", "mean error (mm)"]


def _piped(*args: str) -> list[str]:
    result = invoke(*args, env=_NO_TTY_ENV)
    assert result.exit_code == 0, result.output
    assert not any(mark in result.stdout for mark in _DRAWN), result.stdout
    return result.stdout.splitlines()


def test_cmps_list_piped_is_one_row_per_cmp_with_every_name_whole(remote: Remote) -> None:
    long_name = "n" * 60 + "-" + "m" * 59  # 120 characters: rich at 80 columns cut it
    assert len(long_name) == 120
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        ids = {
            name: client.create_cmp(cmp_create_body(name=name)).id
            for name in ("cli-check-reach", long_name)
        }
    lines = _piped(
        "cmps", "list", "--limit", "500", "--url", remote.base_url, "--api-key", remote.key
    )
    assert lines[0].split("\t") == _CMP_COLUMNS
    rows = {fields[2]: fields for fields in (line.split("\t") for line in lines[1:-1])}
    for name, cmp_id in ids.items():
        fields = rows[name]
        assert len(fields) == len(_CMP_COLUMNS), fields
        assert fields[:3] == [str(cmp_id), "coman_arm", name]
        assert fields[5] == "untrained"
    assert [line for line in lines if "cli-check-reach" in line]  # what `| grep NAME` finds
    assert lines[-1].endswith(" CMPs")  # the count line stays under the rows


def test_every_remote_table_piped_has_its_header_line(remote: Remote) -> None:
    robots = _piped("robots", "--url", remote.base_url, "--api-key", remote.key)
    assert robots[0].split("\t") == ["name", "dof", "joints", "timestep (s)", "K_p by preset (N/m)"]
    assert any(line.split("\t")[0] == "coman_arm" for line in robots[1:])
    jobs = _piped("jobs", "list", "--url", remote.base_url, "--api-key", remote.key)
    header = ["id", "type", "status", "executions", "last e_p (m)", "CMPs", "created"]
    assert jobs[0].split("\t") == header


def test_cmps_show_piped_is_its_fields_one_per_line(remote: Remote) -> None:
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        cmp_id = client.create_cmp(cmp_create_body(name="shown whole")).id
    lines = _piped("cmps", "show", str(cmp_id), "--url", remote.base_url, "--api-key", remote.key)
    fields = dict(line.split("\t") for line in lines)  # a field per line, no header
    assert fields["id"] == str(cmp_id) and fields["name"] == "shown whole"
    assert fields["status"] == "untrained (zero), version 1"


def test_keys_list_and_audit_piped(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'keys.sqlite3'}"
    created = invoke("keys", "create", "--role", "reader", "--name", "piped", "--database-url", url)
    assert created.exit_code == 0, created.output
    keys = _piped("keys", "list", "--database-url", url)
    assert keys[0].split("\t") == ["id", "name", "role", "created", "by", "revoked"]
    assert keys[1].split("\t")[1:3] == ["piped", "reader"]
    audit = _piped("audit", "--database-url", url)
    assert audit[0].split("\t") == ["id", "at", "actor", "action", "target", "detail"]
    assert audit[1].split("\t")[3] == "key.create"


def _table(name: str) -> Table:
    table = Table("id", "name", "detail")
    data_row(table, 7, name, "two\tparts\nand a line")
    return table


def test_print_table_on_a_terminal_keeps_the_rich_table() -> None:
    out = io.StringIO()
    print_table(Console(file=out, force_terminal=True, width=40), _table("x" * 120))
    assert "┃" in out.getvalue() and "…" in out.getvalue()  # rich's box, cut to 40 columns


def test_print_table_piped_flattens_separators_and_keeps_markup_out() -> None:
    out = io.StringIO()
    name = "[bold]not markup[/bold]"  # a name is data: printed as given
    print_table(Console(file=out, force_terminal=False, width=40), _table(name))
    header, row = out.getvalue().splitlines()
    assert header == "id\tname\tdetail"
    assert row.split("\t") == ["7", name, "two parts and a line"]
