"""GET /metrics in Prometheus' text format: requests and latencies per route, jobs by status,
queue depth, persisted executions, GPR fits and cache hits.

Each app has its own registry (several apps live in one test process). Request figures are
counted by the request middleware; the job and GPR figures are read when scraped: the job
tables are the truth across processes and machines, so they are counted there, not here.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from fastapi import APIRouter, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.exposition import generate_latest
from prometheus_client.registry import Collector

from db.models import JobStatus
from db.repository import jobs as jobs_repo

router = APIRouter(tags=["health"])


class Metrics:
    """The app's registry and its request instruments."""

    def __init__(self, app_state: Any) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "cmpdb_requests",
            "HTTP requests by method, route template and status.",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "cmpdb_request_duration_seconds",
            "HTTP request latency by method and route template [s].",
            ["method", "route"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5),
            registry=self.registry,
        )
        self.registry.register(_StateCollector(app_state))

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(method, route).observe(seconds)


class _StateCollector(Collector):
    """Jobs by status, queue depth and executions from the database; GPR counters."""

    def __init__(self, app_state: Any) -> None:
        self.state = app_state

    def collect(self) -> Iterator[Any]:
        jobs = GaugeMetricFamily("cmpdb_jobs", "Jobs by status.", labels=["status"])
        queued = GaugeMetricFamily("cmpdb_queue_depth", "Jobs waiting for a worker.")
        executions = CounterMetricFamily(
            "cmpdb_job_executions", "Executions persisted by every job (rate(): per second)."
        )
        with self.state.db.read() as session:
            counts = jobs_repo.job_status_counts(session)
            total = jobs_repo.count_all_iterations(session)
        for status in JobStatus:
            jobs.add_metric([status.value], float(counts.get(status.value, 0)))
        queued.add_metric([], float(counts.get(JobStatus.QUEUED.value, 0)))
        executions.add_metric([], float(total))
        yield from (jobs, queued, executions)
        cache = self.state.gpr_cache
        fits = CounterMetricFamily("cmpdb_gpr_fits", "GPR models fitted (cache misses).")
        fits.add_metric([], float(cache.fit_count))
        hits = CounterMetricFamily("cmpdb_gpr_cache_hits", "GPR queries served from cache.")
        hits.add_metric([], float(cache.hit_count))
        kinds = CounterMetricFamily(
            "cmpdb_gpr_model_builds", "GPR models built, by kind.", labels=["kind"]
        )
        kinds.add_metric(["full_fit"], float(cache.full_fit_count))
        kinds.add_metric(["incremental_update"], float(cache.update_count))
        kinds.add_metric(["background_refit"], float(cache.refit_count))
        yield from (fits, hits, kinds)


@router.get("/metrics", include_in_schema=False)
def metrics(request: Request) -> Response:
    body = generate_latest(request.app.state.metrics.registry)
    return Response(body, media_type=CONTENT_TYPE_LATEST)
