"""``python -m server.cli``: the ``cmpdb`` command."""

from server.cli.main import main

main()
