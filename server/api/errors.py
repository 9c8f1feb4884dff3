"""Every error as RFC 9457 ``application/problem+json``, with field paths for 422s."""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from db.errors import DatabaseNotWritableError, RecordNotFoundError, StaleVersionError
from server.api.schemas.common import FieldError, Problem, ProblemType
from server.jobs.errors import JobRunnerUnavailableError
from server.learning.errors import InvalidInputError, ModelUnavailableError
from server.services.generalize import NothingToGeneralizeError
from server.services.jobs import JobConflictError

PROBLEM_MEDIA_TYPE = "application/problem+json"
_PROBLEM = {"$ref": "#/components/schemas/Problem"}  # registered by problem_responses
_METHODS = ("DELETE", "GET", "HEAD", "OPTIONS", "PATCH", "POST", "PUT")
#: RFC 9110 names where Python's HTTPStatus still has the older ones.
_TITLES = {413: "Content Too Large", 422: "Unprocessable Content"}
#: The type of each status's problems; a stale version is the one 409 that says more.
_TYPES = {
    400: ProblemType.BAD_REQUEST,
    401: ProblemType.UNAUTHORIZED,
    403: ProblemType.FORBIDDEN,
    404: ProblemType.NOT_FOUND,
    405: ProblemType.METHOD_NOT_ALLOWED,
    409: ProblemType.CONFLICT,
    413: ProblemType.PAYLOAD_TOO_LARGE,
    422: ProblemType.VALIDATION,
    500: ProblemType.INTERNAL,
    503: ProblemType.UNAVAILABLE,
}
log = logging.getLogger(__name__)


def problem_response(
    request: Request,
    status: int,
    detail: str,
    *,
    errors: Sequence[FieldError] | None = None,
    headers: Mapping[str, str] | None = None,
    kind: ProblemType | None = None,
) -> JSONResponse:
    """``kind``: the problem's type when the status alone does not say it."""
    kind = kind or _TYPES.get(status)
    body = Problem(
        type="about:blank" if kind is None else kind.value,
        title=_TITLES.get(status) or HTTPStatus(status).phrase,
        status=status,
        detail=detail,
        instance=request.url.path,
        errors=list(errors) if errors is not None else None,
    )
    return JSONResponse(
        body.model_dump(mode="json", exclude_none=True),
        status_code=status,
        media_type=PROBLEM_MEDIA_TYPE,
        headers=dict(headers) if headers else None,
    )


def field_error(path: Sequence[str | int], detail: str, location: str = "body") -> FieldError:
    parts = [str(part) for part in path]
    return FieldError(
        field=".".join(parts),
        # RFC 6901: "~" and "/" escaped in each token; "" points at the whole body.
        pointer="".join("/" + part.replace("~", "~0").replace("/", "~1") for part in parts),
        detail=detail,
        location=location,
    )


class QueryParameterError(InvalidInputError):
    """Bad input in the query string (InvalidInputError is taken to be about the body)."""


@contextmanager
def field_prefix(prefix: str) -> Iterator[None]:
    """Re-raise the core's InvalidInputError with its field placed under ``prefix``.

    The core names its own arguments ("times", "positions (duration)"); the client needs
    the path in its request body ("demonstration.times").
    """
    try:
        yield
    except InvalidInputError as exc:
        raise InvalidInputError(f"{prefix}.{_core_field(exc.field)}", exc.message) from None


@contextmanager
def fields_renamed(names: dict[str, str]) -> Iterator[None]:
    """Re-raise the core's InvalidInputError for field ``old`` as one for ``names[old]``."""
    try:
        yield
    except InvalidInputError as exc:
        field = _core_field(exc.field)
        if field not in names:
            raise
        raise InvalidInputError(names[field], exc.message) from None


def _core_field(field: str) -> str:
    return field.split(" (", 1)[0]


async def _on_request_validation(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = []
    body = exc.body if isinstance(exc.body, dict) else {}
    for item in exc.errors():
        location, *path = item.get("loc", ("body",))
        message = str(item.get("msg", "invalid"))
        if item.get("type") == "json_invalid":
            # pydantic's loc is the character offset, not a field: the whole body is bad
            where = f" at character {path[0]}" if path else ""
            path, message = [], f"{message}{where}: the body is not valid JSON"
        elif location == "body" and path and path[0] == body.get("type") and path[0] not in body:
            path = path[1:]  # a tagged union's tag (the job "type"), not a key of the body
        errors.append(field_error(path, message, str(location)))
    detail = "; ".join(f"{error.field or error.location}: {error.detail}" for error in errors)
    return problem_response(request, 422, detail or "invalid request", errors=errors)


async def _on_invalid_input(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InvalidInputError)
    field = _core_field(exc.field)
    location = "query" if isinstance(exc, QueryParameterError) else "body"
    error = field_error(field.split("."), exc.message, location)
    return problem_response(request, 422, f"{field}: {exc.message}", errors=[error])


async def _on_not_found(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 404, str(exc))


async def _on_stale(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 409, str(exc), kind=ProblemType.STALE_VERSION)


async def _on_conflict(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 409, str(exc))


async def _on_model_unavailable(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 503, str(exc))


async def _on_runner_unavailable(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 503, str(exc), headers={"Retry-After": "5"})


async def _on_database_down(request: Request, exc: Exception) -> JSONResponse:
    # The driver's text names host and port (never the password); the client needs neither.
    log.error("database unavailable on %s %s: %s", request.method, request.url.path, exc)
    detail = "the database is unavailable; try again later"
    if isinstance(exc, DatabaseNotWritableError):  # the file's path stays in the log
        detail = "the database's files cannot be written (read-only or immutable); try again later"
    return problem_response(request, 503, detail, headers={"Retry-After": "5"})


async def _on_http(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(exc.status_code).phrase
    headers = exc.headers
    if exc.status_code == 405:
        # Starlette names the methods of the path's first route only; RFC 9110 wants all.
        headers = {**(headers or {}), "Allow": _allowed_methods(request)}
    return problem_response(request, exc.status_code, detail, headers=headers)


def _allowed_methods(request: Request) -> str:
    """The methods some route takes at the request's path (asked of every route: FastAPI
    nests the included routers)."""
    return ", ".join(
        method
        for method in _METHODS
        if any(
            route.matches({**request.scope, "method": method})[0] is Match.FULL
            for route in request.app.routes
        )
    )


#: Methods that never write: a 500 on one of them changed nothing.
_READS = frozenset({"GET", "HEAD", "OPTIONS"})


async def unexpected_error(request: Request, exc: Exception) -> JSONResponse:
    rid = str(getattr(request.state, "request_id", "-"))
    log.exception(
        "unhandled error on %s %s",
        request.method,
        request.url.path,
        exc_info=exc,
        extra={"request_id": rid},
    )
    # A write's transaction may have committed before the error (while the answer was
    # built), so only a read can promise that nothing changed.
    detail = (
        "internal error; the request changed nothing"
        if request.method in _READS
        else "internal error; read the resource back before retrying: the change may have "
        "been stored"
    )
    # RequestIdMiddleware, which calls this, puts the id in X-Request-ID too
    return problem_response(request, 500, f"{detail} (request id {rid})")


def _document_problems(app: FastAPI) -> None:
    """Make the OpenAPI say what the handlers above send: a Problem as problem+json.

    FastAPI puts a ``problem_responses`` model under application/json and documents its own
    422 body (HTTPValidationError); it also answers 400 to a body that is not UTF-8.
    """
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = generate()  # the dict FastAPI keeps as app.openapi_schema
        for operations in schema.get("paths", {}).values():
            for operation in operations.values():
                _problems_as_sent(operation)
        for name in ("HTTPValidationError", "ValidationError"):
            schema.get("components", {}).get("schemas", {}).pop(name, None)
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def _problems_as_sent(operation: dict[str, Any]) -> None:
    responses = operation.setdefault("responses", {})
    if "requestBody" in operation:
        responses.setdefault("400", {"description": "Bad Request"})
    for status, response in responses.items():
        if status in ("400", "422") or PROBLEM_MEDIA_TYPE in response.get("content", {}):
            response["content"] = {PROBLEM_MEDIA_TYPE: {"schema": dict(_PROBLEM)}}


def install_problem_handlers(app: FastAPI) -> None:
    handlers: dict[Any, Any] = {
        RequestValidationError: _on_request_validation,
        InvalidInputError: _on_invalid_input,
        RecordNotFoundError: _on_not_found,
        StaleVersionError: _on_stale,
        NothingToGeneralizeError: _on_conflict,
        JobConflictError: _on_conflict,
        ModelUnavailableError: _on_model_unavailable,
        JobRunnerUnavailableError: _on_runner_unavailable,
        # a lost or refused connection (PostgreSQL down, SQLite locked past its timeout)
        OperationalError: _on_database_down,
        StarletteHTTPException: _on_http,
        Exception: unexpected_error,  # RequestIdMiddleware answers first; a fallback
    }
    for exc_type, handler in handlers.items():
        app.add_exception_handler(exc_type, handler)
    _document_problems(app)
