"""``cmpdb robots add``: register a robot of an MJCF file or of MuJoCo Menagerie in a
database (as ``cmpdb keys`` does, on the database directly), and the loader the local
commands use for robots that are not built in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

from server.cli.local.errors import friendly
from server.cli.local.keys import DatabaseUrlOpt, open_database

if TYPE_CHECKING:
    from server.learning.robots import Robot

console = Console()


def _floats(text: str | None, option: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        return tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        console.print(f"[red]error:[/red] {option}: give numbers separated by commas")
        raise typer.Exit(2) from None


def _gains(text: str | None) -> dict[str, Any] | None:
    """``--gains``: a JSON object, inline or in a file."""
    if text is None:
        return None
    path = Path(text)
    raw = path.read_text() if not text.lstrip().startswith("{") and path.is_file() else text
    try:
        value = json.loads(raw)
    except json.JSONDecodeError as exc:
        console.print(f"[red]error:[/red] --gains: not JSON ({exc})")
        raise typer.Exit(2) from None
    if not isinstance(value, dict):
        console.print("[red]error:[/red] --gains: needs a JSON object")
        raise typer.Exit(2)
    return value


@friendly
def add(
    name: Annotated[str, typer.Argument(help="The robot's name (CMPs and jobs use it).")],
    mjcf: Annotated[
        Path | None, typer.Option(help="The MJCF file; its meshes are read beside it.")
    ] = None,
    menagerie: Annotated[
        str | None,
        typer.Option(
            help="A MuJoCo Menagerie model, ROBOT[:MODEL] (franka_emika_panda:panda_nohand)."
        ),
    ] = None,
    ee_body: Annotated[
        str | None, typer.Option(help="End effector: a body (a site is added at its origin).")
    ] = None,
    ee_site: Annotated[str | None, typer.Option(help="End effector: a site of the model.")] = None,
    home: Annotated[
        str | None,
        typer.Option(help="Home posture q1,q2,... in radians (default: the model's keyframe)."),
    ] = None,
    base_body: Annotated[
        str | None,
        typer.Option(help="The fixed base body (default: the one the first joint hangs from)."),
    ] = None,
    torque_limit: Annotated[
        str | None,
        typer.Option(
            help="Motor limits [N m], one or one per joint, for servos without forcerange."
        ),
    ] = None,
    gains: Annotated[
        str | None,
        typer.Option(
            help='Gains over the rule\'s, JSON or a JSON file: {"low": {"kp_n_per_m": 800}}.'
        ),
    ] = None,
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Register a robot: convert its model, derive its gains by rule, store its bytes."""
    from db.vocabulary import RobotSource
    from server.learning.robots.bundle import ModelBundle
    from server.learning.robots.convert import ConversionOptions
    from server.services import robots as service

    if (mjcf is None) == (menagerie is None):
        console.print("[red]error:[/red] give exactly one of --mjcf and --menagerie")
        raise typer.Exit(2)
    options = ConversionOptions(
        ee_body=ee_body,
        ee_site=ee_site,
        base_body=base_body,
        home_qpos=_floats(home, "--home"),
        torque_limit_nm=_floats(torque_limit, "--torque-limit"),
    )
    service.check_name(name)
    if mjcf is not None:
        bundle, source, origin = ModelBundle.from_file(mjcf), RobotSource.MJCF, str(mjcf)
    else:
        assert menagerie is not None
        bundle, origin = service.menagerie_bundle(menagerie)
        source = RobotSource.MENAGERIE
    from db.errors import DuplicateNameError

    with open_database(database_url) as database:
        try:
            done = service.register(
                database,
                name=name,
                bundle=bundle,
                options=options,
                source=source,
                origin=origin,
                gains=_gains(gains),
            )
        except DuplicateNameError as exc:
            console.print(f"[red]error:[/red] {exc}")
            raise typer.Exit(2) from None
    robot = done.robot
    console.print(
        f"registered {name}: {robot.dof} DOF, model {robot.model_sha256[:12]} "
        f"({done.model_zip_bytes / 1e6:.1f} MB zip), source {source.value}",
        markup=False,
    )
    for note in done.notes:
        console.print(f"  {note}", markup=False)
    for preset, g in robot.gains.items():
        console.print(
            f"  {preset}: K_p {g.kp_n_per_m:.0f} N/m, K_d {g.kd_ns_per_m:.0f} N s/m, "
            f"K_n {g.kn_nms_per_rad:.2f} N m s/rad, K_q {g.kq_nm_per_rad:.1f} N m/rad",
            markup=False,
        )
    console.print(f"  learning rate r (alpha_t = r K_p): {dict(robot.learning_rate)}", markup=False)


def load_any_robot(name: str, database_url: str | None) -> Robot:
    """A built-in robot, else the one registered in the database (``--database-url``, else
    CMPDB_DATABASE_URL)."""
    from server.learning import robots as built_in

    if name in built_in.list_robots() or (database_url is None and not _has_default_db()):
        return built_in.load_robot(name)
    from db.robot_models import DatabaseRobots

    with open_database(database_url, create=False) as database:
        robot = DatabaseRobots(database).load_robot(name)
        robot.model  # noqa: B018 (built while the database is open)
        return robot


def _has_default_db() -> bool:
    from server.settings import Settings

    url = Settings().database_url
    return not url.startswith("sqlite:///") or Path(url.removeprefix("sqlite:///")).exists()
