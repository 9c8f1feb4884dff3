"""Typed errors of the learning core. Everything raised on bad input derives from CmpError."""

from __future__ import annotations


class CmpError(Exception):
    """Root of every error raised by :mod:`server.learning`."""


class InvalidInputError(CmpError, ValueError):
    """An argument is malformed. ``field`` names it (dotted path for nested values)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class ModelUnavailableError(CmpError):
    """A robot model could not be loaded; the message says how to get it."""


class DivergenceError(CmpError):
    """A simulation produced non-finite values or left the admissible torque range."""
