"""The commands that need no service: --version, db current/downgrade, help texts, and
the local learn and progress line."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import click
import typer
from rich.console import Console

from server import __version__
from server.cli.app import app
from server.cli.local.db import head_revision
from server.cli.progress import executions
from tests.cli.conftest import failed_cleanly, invoke


def test_version() -> None:
    result = invoke("--version")
    assert result.exit_code == 0 and result.output.strip() == f"cmpdb {__version__}"


def test_db_current_and_downgrade(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'cmpdb.sqlite3'}"
    head = head_revision()
    assert invoke("db", "upgrade", "--database-url", url).exit_code == 0
    current = invoke("db", "current", "--database-url", url)
    assert f"at revision {head}, head {head} (up to date)" in current.output, current.output
    back = invoke("db", "downgrade", "--database-url", url, "--", "-1")
    assert back.exit_code == 0, back.output
    assert "behind" in invoke("db", "current", "--database-url", url).output
    refused = invoke("db", "downgrade", "base", "--database-url", url)
    assert failed_cleanly(refused) and "--yes" in refused.output
    base = invoke("db", "downgrade", "base", "--yes", "--database-url", url)
    assert "at revision None" in base.output, base.output
    assert "empty" in invoke("db", "current", "--database-url", url).output
    unknown = invoke("db", "downgrade", "nope", "--database-url", url)
    assert failed_cleanly(unknown) and "nope" in unknown.output, unknown.output


def test_help_does_not_import_mujoco() -> None:
    code = (
        "import sys; from typer.testing import CliRunner; from server.cli.app import app; "
        "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0, r.output; "
        "print('mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _commands(command: click.Command, path: str = "cmpdb") -> list[tuple[str, click.Command]]:
    found = [(path, command)]
    if isinstance(command, click.Group):
        for name, sub in command.commands.items():
            found.extend(_commands(sub, f"{path} {name}"))
    return found


def test_every_option_has_help() -> None:
    missing = [
        f"{path} {param.opts[0]}"
        for path, command in _commands(typer.main.get_command(app))
        for param in command.params
        if isinstance(param, click.Option) and not param.help
    ]
    assert not missing


def test_local_learn_without_cmp() -> None:
    result = invoke("learn", "--max-iterations", "1")
    assert result.exit_code == 1, result.output  # 1 iteration does not converge
    assert "learning iterations 1, executions 1" in result.output


def test_progress_ends_with_a_summary_line() -> None:
    out = io.StringIO()
    log = SimpleNamespace(e_p=0.012, mean_error_m=0.0004)
    with executions(Console(file=out, width=100), "reach") as on_iteration:
        on_iteration(0, 0, log)  # run_reach's callback
        on_iteration("warm", 1, 0, log)  # run_expand's, with its phase
    assert "reach: 2 executions, " in out.getvalue()


def test_an_unexpected_error_ends_with_its_message() -> None:
    result = invoke("db", "upgrade", "--database-url", "bogus://nowhere")
    assert failed_cleanly(result), result.output
    assert "error: NoSuchModuleError" in result.output


def test_a_worker_on_sqlite_is_refused_before_it_creates_anything(tmp_path: Path) -> None:
    """It created and migrated the SQLite file, then refused: 'needs a PostgreSQL URL'."""
    path = tmp_path / "never.sqlite3"
    refused = invoke("worker", "--database-url", f"sqlite:///{path}", "--burst")
    assert failed_cleanly(refused) and "PostgreSQL queue" in refused.output
    assert not path.exists()


def test_python_m_runs_the_command_as_the_script_does() -> None:
    for module in ("server.cli", "server.cli.main"):  # __main__.py, and main.py itself
        done = subprocess.run(
            [sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout == f"cmpdb {__version__}\n"
