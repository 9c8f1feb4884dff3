"""Queries c given on the command line (``--query 0.1,0``) or in a JSON file."""

from __future__ import annotations

import json
import math
from pathlib import Path

from server.cli.remote.client import fail


def parse_query(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        fail(f"--query {text!r}: expected comma-separated numbers, e.g. 0.1,0")
    if not all(math.isfinite(v) for v in values):
        fail(f"--query {text!r}: every number must be finite (no nan or inf)")
    return values


def read_queries(queries: list[str] | None, queries_file: Path | None) -> list[list[float]]:
    """The queries of ``--query`` options, then those of a JSON file (a list of lists)."""
    parsed = [parse_query(text) for text in queries or ()]
    if queries_file is not None:
        try:
            loaded = json.loads(queries_file.read_text())
        except (OSError, ValueError) as exc:
            fail(f"{queries_file}: {exc}")
        ok = isinstance(loaded, list) and all(isinstance(row, list) for row in loaded)
        if not ok:
            fail(f"{queries_file}: expected a JSON list of queries, e.g. [[0.1, 0], [0, 0.1]]")
        for i, row in enumerate(loaded):
            numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            if not numbers or not all(math.isfinite(v) for v in row):
                fail(f"{queries_file}: query {i} {row!r}: expected finite numbers")
        parsed.extend(loaded)
    if not parsed:
        fail("give at least one --query (or --queries-file)")
    return parsed
