"""Errors a job runner raises to the API (apart from the runners, which import each other's
modules lazily: no import cycle)."""

from __future__ import annotations


class JobRunnerUnavailableError(Exception):
    """The runner cannot take a job now (stopped, or its queue unreachable): POST /jobs
    answers 503 and keeps no job it could not hand over."""
