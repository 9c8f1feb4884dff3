"""How the CLI prints its tables."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text


def data_row(table: Table, *cells: object) -> None:
    """Add a row whose cells are data (names, details), never rich markup."""
    table.add_row(*(Text(str(cell)) for cell in cells))
