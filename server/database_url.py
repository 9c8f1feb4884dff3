"""Database URLs as the service shows them: the one check and the redaction that both the
settings (what logs and output print) and ``db.engine`` (what it refuses to connect to) need.

A leaf: it imports neither ``server.settings`` nor ``db``, so each may import it.
"""

from __future__ import annotations

from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError


def unencoded_credentials(url: str) -> bool:
    """Whether the user name or password of ``url`` holds an unencoded "@", "/", "?" or "#"
    (before its last "@"), so that no URL parser can tell where the password ends."""
    rest = url.partition("://")[2]
    at = rest.rfind("@")
    return at >= 0 and any(ch in rest[:at] for ch in "@/?#")


def redacted_url(url: str) -> str:
    """``url`` with any password replaced by ``***``: what logs, output and errors show."""
    scheme, sep, rest = url.partition("://")
    if sep and unencoded_credentials(url):  # SQLAlchemy would cut the password short and
        # show the rest of it as host, path or query
        return f"{scheme}://***@{rest[rest.rindex('@') + 1 :]}"
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:  # not a URL SQLAlchemy reads: show its scheme only
        return scheme + "://***" if sep else "***"
