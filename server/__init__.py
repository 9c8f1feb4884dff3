"""cmpdb: a service that learns, stores and generalizes Compliant Movement Primitives."""

__version__ = "0.1.0"
