"""The FastAPI application factory."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.routing import APIRoute
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from db.migrate import upgrade
from server import __version__
from server.access import KeyStore, check_access, is_loopback
from server.api import metrics, viewer_proxy
from server.api.auth import AUTH_RESPONSES, READ_ACCESS
from server.api.body_limit import BodyLimitMiddleware
from server.api.cache import PublicJsonCache
from server.api.catalog import RobotCatalog, RobotRegistry
from server.api.docs import install_docs
from server.api.errors import install_problem_handlers
from server.api.head import HeadAsGetMiddleware
from server.api.metrics import Metrics
from server.api.request_log import RequestIdMiddleware
from server.api.routes import (
    access,
    cmps,
    generalize,
    hardware,
    health,
    jobs,
    robots,
    root,
    transfer,
)
from server.api.viewer_process import start_viewer_process
from server.jobs.runners import JobRunner, make_runner
from server.learning.generalize import GprCache
from server.learning.gpr.threads import pin_single_threaded_blas
from server.settings import Settings, get_settings

log = logging.getLogger(__name__)


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    database: Database = app.state.db
    # The API's GPR work is small: one BLAS thread, set once (see gpr.threads).
    await run_in_threadpool(pin_single_threaded_blas)
    # The service upgrades the schema at start (`cmpdb db upgrade` does it explicitly).
    await run_in_threadpool(upgrade, database.engine)
    await run_in_threadpool(check_access, app.state.settings, database)
    # The built-in arms' model bytes and hash, stored as a user's robot's are (imported
    # here: MuJoCo loads with it).
    from db.robot_models import seed_built_in_models

    seeded = await run_in_threadpool(seed_built_in_models, database)
    if seeded:
        log.info("built-in robot models stored: %s", ", ".join(seeded))
    runner: JobRunner = app.state.runner
    interrupted = await run_in_threadpool(runner.start, database)
    if interrupted:
        log.warning("jobs interrupted by the last shutdown: %s (POST .../resume)", interrupted)
    settings: Settings = app.state.settings
    # A live view of its own (CMPDB_VIEWER_UPSTREAM), else a child on loopback; either way
    # browsers reach it only through the key-checked proxy at /viewer/.
    view = None
    if settings.viewer_upstream is None:
        view = await run_in_threadpool(start_viewer_process, settings)
    app.state.viewer = view
    upstream = settings.viewer_upstream or (None if view is None else view.url)
    app.state.viewer_proxy = None if upstream is None else viewer_proxy.ViewerUpstream(upstream)
    if upstream is None:
        log.info("live view: off")
    else:
        where = f"http://{settings.host}:{settings.port}/viewer/"
        log.info("live view: %s (viser at %s)", where, upstream)
    try:
        yield
    finally:
        if app.state.viewer_proxy is not None:
            await app.state.viewer_proxy.aclose()
        if view is not None:
            view.stop()
        runner.close()
        database.close()


def operation_id(route: APIRoute) -> str:
    """``{tag}-{name}``: the route function's name less its resource's noun, so that
    ``create_cmp`` under tag "cmps" is ``cmps-create`` (generated clients name methods so)."""
    if not route.tags:  # only routes left out of the schema (GET /, /viewer/)
        return route.name
    tag = str(route.tags[0])
    name = route.name.removesuffix(f"_{tag}").removesuffix(f"_{tag.removesuffix('s')}")
    return f"{tag}-{name}"


def create_app(
    settings: Settings | None = None, *, robot_registry: RobotRegistry | None = None
) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(
        title="cmpdb",
        version=__version__,
        summary="Learn, store and generalize Compliant Movement Primitives.",
        openapi_url="/api/v1/openapi.json",
        docs_url=None,  # served by api.docs, with no CDN
        redoc_url=None,
        generate_unique_id_function=operation_id,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.db = Database.connect(settings.database_url)
    app.state.robots = RobotCatalog(robot_registry, app.state.db)
    app.state.cmp_cache = PublicJsonCache()
    app.state.runner = make_runner(settings)
    app.state.gpr_cache = GprCache()  # fitted GPR models per (robot, query space, version)
    app.state.metrics = Metrics(app.state)
    # Beyond loopback a key is always required, even when none exists (then nothing is
    # allowed): revoking the last key must never open the service to the network.
    app.state.keys = KeyStore(app.state.db, always_required=not is_loopback(settings.host))
    install_problem_handlers(app)
    app.add_middleware(HeadAsGetMiddleware)  # innermost: auth and routes see a GET
    app.add_middleware(
        BodyLimitMiddleware,
        max_body_bytes=settings.max_body_bytes,
        larger={("POST", "/api/v1/robots"): settings.max_model_bytes},
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=["X-Request-ID", "Location"],
        )
    # outermost: its id and timing cover the body check too
    app.add_middleware(RequestIdMiddleware, metrics=app.state.metrics)
    app.include_router(root.router)  # GET /: links for a browser, not in the schema
    install_docs(app)  # /api/v1/docs and /api/v1/redoc: no key, as the schema itself
    # /viewer/: the live view, reader key checked by the proxy itself; not in the schema
    app.include_router(viewer_proxy.router)
    # GET /metrics: Prometheus, not in the schema; scrapers send a reader key
    app.include_router(metrics.router, dependencies=READ_ACCESS)
    app.include_router(health.router, prefix="/api/v1")  # liveness/readiness: no key
    # Every other route needs at least a reader key; writes name their role themselves.
    # transfer first: POST /cmps/import must not be shadowed by /cmps/{cmp_id} routes.
    for module in (robots, transfer, cmps, generalize, jobs, hardware, access):
        app.include_router(
            module.router, prefix="/api/v1", dependencies=READ_ACCESS, responses=AUTH_RESPONSES
        )
    return app
