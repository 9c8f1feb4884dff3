"""The CMP database: SQLAlchemy 2.0 models, repository functions and Alembic migrations.

Storage format (portable between SQLite and PostgreSQL): every array is a JSON list of
numbers (nested lists for matrices) written with Python's ``repr`` of each float, which
reads back to the identical float64. The engine's JSON serializer refuses NaN and Inf
(``allow_nan=False``), so a non-finite number can never reach a row; values are also
checked by the learning core's value types before they are written.
"""
