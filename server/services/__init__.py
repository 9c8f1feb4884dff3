"""The service layer: what a route does, without HTTP (routes in server/api stay thin).

Functions here take a database, caches and plain values, read and write through
``db.repository`` and the learning core, and raise domain errors that the API's problem
handlers turn into statuses (``server.api.errors``).
"""
