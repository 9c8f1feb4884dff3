"""``cmpdb robots``: the robots a service can simulate (``cmpdb robots add``, the group's
command, registers one: server/cli/local/robots.py)."""

from __future__ import annotations

import typer
from rich.table import Table

from server.cli.output import print_table
from server.cli.remote.client import connect, console, print_json
from server.cli.remote.options import ApiKeyOpt, JsonOpt, UrlOpt


def robots(
    ctx: typer.Context, url: UrlOpt = None, api_key: ApiKeyOpt = None, as_json: JsonOpt = False
) -> None:
    """The robots the service can simulate, with their gain presets."""
    if ctx.invoked_subcommand is not None:
        return None
    with connect(url, api_key) as client:
        reply = client.list_robots()
    if as_json:
        return print_json(reply)
    table = Table("name", "dof", "joints", "timestep (s)", "K_p by preset (N/m)")
    for robot in reply.data:
        gains = ", ".join(f"{k} {g.kp_n_per_m:g}" for k, g in robot.default_gains.items())
        table.add_row(
            robot.name, str(robot.dof), " ".join(robot.joint_names), f"{robot.timestep:g}", gains
        )
    print_table(console, table)
    return None
