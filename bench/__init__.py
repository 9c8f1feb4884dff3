"""Benchmarks (`make bench`): each module in SUITES returns a dict of named figures."""
