"""The commands on a running service, through ``server.client``.

Each takes ``--url`` and ``--api-key`` (or CMPDB_URL, CMPDB_API_KEY) and ends an error of the
service with its message and exit status 1.
"""
