"""Optional parts of cmpdb: a missing one names the extra that installs it.

The base install is the learning core (``import cmpdb``, :mod:`server.learning`); pyproject's
extras add the rest: ``server`` (API, database, client, ``cmpdb`` command), ``team``
(PostgreSQL and the procrastinate queue), ``viewer`` (the live 3D view, viser) and
``reports`` (``cmpdb reproduce``'s figures, matplotlib). The standard library only here: this
module must import wherever the rest may not.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from importlib.util import find_spec

#: Our own top-level packages: a missing one of these is a bug, never a missing extra.
_OURS = frozenset({"cmpdb", "server", "db", "web_viewer"})


def install_hint(extra: str) -> str:
    return f"pip install 'cmpdb[{extra}]' (in a checkout: pip install -e '.[{extra}]')"


class MissingExtraError(ModuleNotFoundError):
    """``what`` needs ``module``, which the ``extra`` of cmpdb installs."""

    def __init__(self, extra: str, what: str, module: str) -> None:
        super().__init__(
            f"{what} needs {module!r}, from cmpdb's [{extra}] extra: {install_hint(extra)}",
            name=module,
        )
        self.extra = extra


@contextmanager
def needs(extra: str, what: str) -> Iterator[None]:
    """Turn a third-party module missing inside the block into :class:`MissingExtraError`,
    as ``with needs("team", "the procrastinate job runner"): import procrastinate``."""
    try:
        yield
    except ModuleNotFoundError as exc:
        name = exc.name
        if isinstance(exc, MissingExtraError) or name is None or name.partition(".")[0] in _OURS:
            raise
        raise MissingExtraError(extra, what, name) from exc


def installed(module: str) -> bool:
    """Whether ``module`` can be imported, without importing it."""
    try:
        return find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package is missing, or sys.modules holds None
        return False
