"""Figures and files written from protocol reports (matplotlib; outside the pure core)."""

from server.extras import needs

with needs("reports", "`cmpdb reproduce` (server.reports)"):
    import matplotlib  # noqa: F401
