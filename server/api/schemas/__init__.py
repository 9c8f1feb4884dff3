"""Pydantic schemas of the REST API, split by resource and role (Create, Update, Public)."""
