"""How the CLI prints a table: rich's box on a terminal; plain tab-separated rows when stdout
is piped (``cmpdb cmps list | grep NAME``), as ``gh`` and ``kubectl`` print them.

Piped, rich would cut the table to 80 columns and a name to ``cli-chec…`` inside box
characters. The plain rows have one header line (none for a header-less table, such as the
fields of ``cmps show``), no colour, and every cell whole.
"""

from __future__ import annotations

import re

from rich.console import Console
from rich.table import Table
from rich.text import Text

#: A tab or line break inside a cell would split its row: it prints as one space.
_SEPARATORS = re.compile(r"[\t\r\n]+")


def data_row(table: Table, *cells: object) -> None:
    """Add a row whose cells are data (names, details), never rich markup."""
    table.add_row(*(Text(str(cell)) for cell in cells))


def print_table(console: Console, table: Table) -> None:
    """``table`` on ``console``: the rich table on a terminal, else its plain rows.

    "Terminal" is rich's own judgement (``Console.is_terminal``: a tty, or FORCE_COLOR /
    TTY_COMPATIBLE=1 set), the one that also decides whether colour is printed.
    """
    if console.is_terminal:
        console.print(table)
        return
    lines = []
    if table.show_header:
        lines.append(_line(console, [column.header for column in table.columns]))
    columns = [list(column.cells) for column in table.columns]
    lines.extend(_line(console, [cells[i] for cells in columns]) for i in range(table.row_count))
    # Straight to the file: rich's print would expand the tabs and wrap the line.
    console.file.write("".join(f"{line}\n" for line in lines))
    console.file.flush()


def _line(console: Console, cells: list[object]) -> str:
    return "\t".join(_SEPARATORS.sub(" ", _plain(console, cell)) for cell in cells)


def _plain(console: Console, cell: object) -> str:
    """The text a cell shows, without its styles (a str cell is rich markup, as in rich)."""
    if isinstance(cell, Text):
        return cell.plain
    if isinstance(cell, str):
        return console.render_str(cell).plain
    raise TypeError(f"a table cell must be a str or a rich Text, not {type(cell).__name__}")
