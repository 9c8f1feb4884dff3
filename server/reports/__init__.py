"""Figures and files written from protocol reports (matplotlib; outside the pure core)."""
