"""The ``cmpdb`` command: ``main`` is the console script, ``app`` builds the typer app.

This file imports nothing: ``server.cli.main`` must load on the base install, without typer,
to say what to install.
"""
