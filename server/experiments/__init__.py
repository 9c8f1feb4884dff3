"""Experiment protocols of the paper (§IV), as pure functions returning reports.

Outside the core: they import ``server.learning`` only, and only the reports
(``server.reports``), ``cmpdb reproduce``, the benchmarks and the tests import them.
"""
