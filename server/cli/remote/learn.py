"""``cmpdb learn --cmp ID``: queue a learn job of a stored CMP on a service."""

from __future__ import annotations

from server.cli.remote.jobs import submit


def learn_job(
    cmp_id: int,
    *,
    init: str | None,
    e_c: float | None,
    max_iterations: int | None,
    engine: str | None,
    free_space_only: bool,
    gain_floor: bool,
    watch: bool,
    url: str | None,
    api_key: str | None,
    as_json: bool,
) -> None:
    """Create the job (the options left out: the service's defaults); print or watch it."""
    options = {"init": init, "e_c": e_c, "max_iterations": max_iterations, "engine": engine}
    options["learn_in_contact"] = False if free_space_only else None
    options["gain_floor"] = True if gain_floor else None
    body = {"type": "learn", "cmp_id": cmp_id}
    submit(body, options, watch=watch, url=url, api_key=api_key, as_json=as_json)
