"""Every job runner implements the whole ``JobRunner`` Protocol, with its signatures: the
API calls each method on whichever runner the settings chose, without asking."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest

from server.jobs import distributed, embedded, runners
from server.jobs.runners import JobRunner

#: The Protocol's methods (``typing.get_protocol_members`` needs Python 3.13).
MEMBERS = sorted(
    name
    for name, value in vars(JobRunner).items()
    if not name.startswith("_") and inspect.isfunction(value)
)
#: Every runner class of server.jobs: a new one is checked without being listed here.
RUNNERS = sorted(
    {
        value
        for module in (runners, embedded, distributed)
        for name, value in vars(module).items()
        if inspect.isclass(value)
        and name.endswith("Runner")
        and value is not JobRunner
        and value.__module__ == module.__name__
    },
    key=lambda cls: cls.__name__,
)


def _parameters(method: Callable[..., object]) -> list[str]:
    return list(inspect.signature(method).parameters)


def test_the_protocol_and_the_runners_are_found() -> None:
    assert {"start", "submit", "abort", "close", "ready"} <= set(MEMBERS)
    assert {cls.__name__ for cls in RUNNERS} == {
        "NoRunner",
        "EmbeddedRunner",
        "ProcrastinateRunner",
    }


@pytest.mark.parametrize("runner", RUNNERS, ids=lambda cls: cls.__name__)
def test_each_runner_has_every_method_of_the_protocol(runner: type) -> None:
    missing = [name for name in MEMBERS if not callable(getattr(runner, name, None))]
    assert missing == [], f"{runner.__name__} lacks {missing}"
    # the same number of parameters (the API passes them by position)
    for name in MEMBERS:
        wanted = len(_parameters(getattr(JobRunner, name)))
        assert len(_parameters(getattr(runner, name))) == wanted, (runner.__name__, name)
