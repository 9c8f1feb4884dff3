"""The ``cmpdb`` console script. It imports nothing beyond the base install, so that without
the server extra it still runs and says, in one line, what to install."""

from __future__ import annotations

from server.extras import MissingExtraError


def main() -> None:
    try:
        from server.cli.app import app
    except MissingExtraError as exc:
        raise SystemExit(f"cmpdb: {exc}") from None
    app()


if __name__ == "__main__":
    main()
