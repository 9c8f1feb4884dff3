"""Each request's duration, as logged and as counted for GET /metrics, is the time it took
(issue 28: a flag that reused the clock's name timed every request from the machine's boot,
and one GET /ready counted 4,250 s).

The app is the real one (its middleware and its Metrics) with one route added that sleeps
a known 250 ms. Every duration logged lies between that and what the client measured
around the request; their median, and the histogram's sum over the requests, lie within
20 % of it. The sleep is long so that the 20 % is not spent on the middleware itself: on
a loaded CI host a 50 ms sleep logged 60-78 ms (median 61 ms, over the bound), so the
stack's own cost there is 10-28 ms, 4-11 % of 250 ms.
"""

from __future__ import annotations

import asyncio
import logging
import re
import statistics
import time

from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from server.api.main import create_app
from server.settings import Settings

SLEEP_S = 0.250
#: The issue's bound: logged and counted durations within 20 % of the known one.
TOLERANCE = 0.20
REQUESTS = 5
ROUTE = "/api/v1/test-sleep"
_LINE = re.compile(rf"^GET {re.escape(ROUTE)} 200 (?P<ms>[0-9.]+) ms$")


def _duration_sum_s(client: TestClient) -> tuple[float, float]:
    """(count, sum [s]) of the request-duration histogram for the sleeping route."""
    values: dict[str, float] = {}
    for family in text_string_to_metric_families(client.get("/metrics").text):
        for sample in family.samples:
            if sample.labels.get("route") == ROUTE and sample.name.startswith(
                "cmpdb_request_duration_seconds_"
            ):
                values[sample.name.rsplit("_", 1)[1]] = sample.value
    return values["count"], values["sum"]


def test_a_request_of_known_duration_is_logged_and_counted_as_long(tmp_path, caplog) -> None:
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 't.sqlite3'}", viewer_port=0, job_runner="none"
    )
    app = create_app(settings)

    async def sleep_known() -> dict[str, float]:
        await asyncio.sleep(SLEEP_S)
        return {"slept_s": SLEEP_S}

    app.add_api_route(ROUTE, sleep_known, methods=["GET"])
    client_ms = []
    with TestClient(app) as client, caplog.at_level(logging.INFO, logger="cmpdb.request"):
        client.get(ROUTE)  # the first request of an app builds its middleware stack
        caplog.clear()
        count_before, sum_before = _duration_sum_s(client)
        for _ in range(REQUESTS):
            started = time.perf_counter()
            assert client.get(ROUTE).status_code == 200
            client_ms.append((time.perf_counter() - started) * 1e3)
        count, total_s = _duration_sum_s(client)
    logged_ms = [
        float(match["ms"])
        for record in caplog.records
        if record.name == "cmpdb.request" and (match := _LINE.match(record.getMessage()))
    ]
    print(f"logged {logged_ms} ms, client {[round(v, 1) for v in client_ms]} ms")
    assert len(logged_ms) == REQUESTS
    for logged, seen in zip(logged_ms, client_ms, strict=True):
        assert SLEEP_S * 1e3 <= logged <= seen, (logged_ms, client_ms)  # inside the client's
    assert statistics.median(logged_ms) <= SLEEP_S * 1e3 * (1 + TOLERANCE), logged_ms
    assert count - count_before == REQUESTS
    counted_s = total_s - sum_before
    assert abs(counted_s - REQUESTS * SLEEP_S) <= TOLERANCE * REQUESTS * SLEEP_S, counted_s
    assert abs(counted_s - sum(logged_ms) / 1e3) < 1e-3  # the log and the metric agree
