"""`cmpdb keys create|list|revoke`, `cmpdb audit`, and `cmpdb serve`'s start rule."""

from __future__ import annotations

from fastapi.testclient import TestClient
from typer.testing import CliRunner

from server.api.main import create_app
from server.cli.app import app as cli
from server.settings import Settings
from tests.utils import serving_in_thread


def _run(*args: str) -> str:
    result = CliRunner().invoke(cli, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_keys_from_the_command_line(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'keys.sqlite3'}"
    output = _run(
        "keys", "create", "--role", "writer", "--name", "lab-robot", "--database-url", url
    )
    key = output.strip().splitlines()[-1]  # the last line is the key alone
    assert key.startswith("cmpdb_") and "shown this once" in output
    listed = _run("keys", "list", "--database-url", url)
    assert "lab-robot" in listed and "writer" in listed and key not in listed

    with TestClient(create_app(Settings(database_url=url, viewer_port=0))) as client:
        auth = {"Authorization": f"Bearer {key}"}
        assert client.get("/api/v1/cmps").status_code == 401  # a key exists: required now
        assert client.get("/api/v1/cmps", headers=auth).status_code == 200
        assert client.get("/api/v1/keys", headers=auth).status_code == 403  # writer < admin
        assert "revoked" in _run("keys", "revoke", "lab-robot", "--database-url", url)
        client.app.state.keys.forget_all()  # type: ignore[attr-defined]  # else within 10 s
        assert client.get("/api/v1/cmps", headers=auth).status_code == 401

    audit = " ".join(_run("audit", "--database-url", url).split())
    assert "key.create" in audit and "key.revoke" in audit and "cli" in audit


def test_audit_reads_a_service_or_an_existing_database_only(tmp_path) -> None:
    """With CMPDB_URL set it read ./var/cmpdb.sqlite3 instead, creating it if missing."""
    url = f"sqlite:///{tmp_path / 'audit.sqlite3'}"
    output = _run("keys", "create", "--role", "admin", "--name", "boss", "--database-url", url)
    key = output.strip().splitlines()[-1]
    with serving_in_thread(create_app(Settings(database_url=url, viewer_port=0))) as root:
        remote = " ".join(_run("audit", "--url", root, "--api-key", key).split())
    assert "key.create" in remote and "boss" in remote
    missing = tmp_path / "none.sqlite3"
    result = CliRunner().invoke(cli, ["audit", "--database-url", f"sqlite:///{missing}"])
    assert result.exit_code == 1 and "no database at" in result.output
    assert not missing.exists()


def test_bad_key_requests_name_what_is_wrong(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'bad.sqlite3'}"
    runner = CliRunner()
    wrong_role = runner.invoke(
        cli, ["keys", "create", "--role", "boss", "--name", "x", "--database-url", url]
    )
    assert wrong_role.exit_code == 1 and "--role" in wrong_role.output
    _run("keys", "create", "--role", "reader", "--name", "x", "--database-url", url)
    twice = runner.invoke(
        cli, ["keys", "create", "--role", "reader", "--name", "x", "--database-url", url]
    )
    assert twice.exit_code == 1 and "exists already" in twice.output
    missing = runner.invoke(cli, ["keys", "revoke", "nobody", "--database-url", url])
    assert missing.exit_code == 1 and "'nobody' not found" in missing.output


def test_serve_refuses_the_network_without_keys(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'serve.sqlite3'}"
    refused = CliRunner().invoke(cli, ["serve", "--host", "0.0.0.0", "--database-url", url])
    assert refused.exit_code == 2
    message = " ".join(refused.output.split())
    assert "refusing to serve on 0.0.0.0" in message
    assert "cmpdb keys create --role admin --name NAME" in message
