"""A typed Python client of the cmpdb REST API (/api/v1), sync and async, on httpx.

Requests and replies are the service's own pydantic schemas (server.api.schemas); a body
may also be a plain mapping, which the service validates. Errors are the exceptions of
``server.client.errors``, all under ``CmpdbError``::

    with CmpdbClient("http://127.0.0.1:8000", api_key=key) as client:
        cmp = client.create_cmp(body)  # or create_cmp_from_files(robot, name, c, ["a.csv"])
        job = client.create_job({"type": "learn", "cmp_id": cmp.id})
        for event in client.iter_events(job.id):  # resumes over dropped connections
            print(event)
        print(client.wait(job.id).status)
"""

from server.extras import needs

# It shares the API's schemas, so it needs what the service does.
with needs("server", "cmpdb's HTTP client"):
    from server.client.aio import AsyncCmpdbClient
    from server.client.calls import OPERATIONS
    from server.client.errors import (
        CmpdbError,
        Conflict,
        ConnectionFailed,
        Forbidden,
        Invalid,
        NotFound,
        ServerError,
        StaleVersion,
        Unauthorized,
        Unavailable,
    )
    from server.client.events import IterationEvent, JobEvent, StatusEvent
    from server.client.recordings import RecordingError
    from server.client.sync import CmpdbClient

__all__ = [
    "OPERATIONS",
    "AsyncCmpdbClient",
    "CmpdbClient",
    "CmpdbError",
    "Conflict",
    "ConnectionFailed",
    "Forbidden",
    "Invalid",
    "IterationEvent",
    "JobEvent",
    "NotFound",
    "RecordingError",
    "ServerError",
    "StaleVersion",
    "StatusEvent",
    "Unauthorized",
    "Unavailable",
]
