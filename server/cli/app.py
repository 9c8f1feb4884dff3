"""The ``cmpdb`` typer app. Every command and group is registered here, in the two lists
below, in the order ``cmpdb --help`` shows them (the commands, then the groups).

Each command is wrapped in ``root.last_resort`` as it is registered: no registration depends
on the place of another.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from server.extras import needs

with needs("server", "the cmpdb command"):
    import typer

from server.cli import learn, robot_client
from server.cli.local import audit, db, keys, reproduce, serve, viewer, worker
from server.cli.local import robots as local_robots
from server.cli.remote import cmps, expand, generalize, hardware, jobs, robots
from server.cli.root import last_resort, root

Command = Callable[..., Any]

COMMANDS: dict[str, Command] = {
    "serve": serve.serve,
    "audit": audit.audit,
    "worker": worker.worker,
    "viewer": viewer.viewer,
    "learn": learn.learn,  # here, or with --cmp as a job of a service
    "generalize": generalize.generalize,
    "expand": expand.expand,
    "robot-client": robot_client.robot_client,
}
#: Each group: its help line and its commands.
GROUPS: dict[str, tuple[str, dict[str, Command]]] = {
    "db": (
        "The CMP database: schema migrations.",
        {"upgrade": db.upgrade, "current": db.current, "downgrade": db.downgrade},
    ),
    "reproduce": (
        "Reproduce the paper's experiments (figures + JSON).",
        {
            "reach": reproduce.reproduce_reach,
            "expand": reproduce.reproduce_expand,
            "beyond": reproduce.reproduce_beyond,
            "hammer": reproduce.reproduce_hammer,
            "all": reproduce.reproduce_all,
        },
    ),
    "robots": (
        "The robots of a service (`cmpdb robots`), and registering one (`add`).",
        {"add": local_robots.add},
    ),
    "keys": (
        "API keys (team mode): create, list, revoke.",
        {"create": keys.create, "list": keys.list_keys, "revoke": keys.revoke},
    ),
    "cmps": (
        "CMPs of a service: create, list, show, export, import, delete.",
        {
            "create": cmps.create,
            "list": cmps.list_cmps,
            "show": cmps.show,
            "export": cmps.export,
            "import": cmps.import_cmp,
            "delete": cmps.delete,
        },
    ),
    "jobs": (
        "Learning jobs of a service: list, show, watch, cancel, resume, create-hardware.",
        {
            "list": jobs.list_jobs,
            "show": jobs.show,
            "watch": jobs.watch,
            "cancel": jobs.cancel,
            "resume": jobs.resume,
            "create-hardware": hardware.create_hardware,
        },
    ),
}
#: Groups that do something themselves when given no command: ``cmpdb robots`` lists.
GROUP_CALLBACKS: dict[str, Command] = {"robots": robots.robots}


def build() -> typer.Typer:
    """A fresh app of COMMANDS and GROUPS, with ``--version`` (``root``)."""
    app = typer.Typer(help="cmpdb: learn, store and generalize Compliant Movement Primitives.")
    app.callback()(root)
    _register(app, COMMANDS)
    for name, (help_text, commands) in GROUPS.items():
        group = typer.Typer(help=help_text, invoke_without_command=name in GROUP_CALLBACKS)
        if name in GROUP_CALLBACKS:
            group.callback()(last_resort(GROUP_CALLBACKS[name]))
        _register(group, commands)
        app.add_typer(group, name=name)
    return app


def _register(typer_app: typer.Typer, commands: Mapping[str, Command]) -> None:
    for name, command in commands.items():
        typer_app.command(name)(last_resort(command))


app = build()
