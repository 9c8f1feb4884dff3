"""Experiment protocols of the paper (§IV), as pure functions returning reports."""
