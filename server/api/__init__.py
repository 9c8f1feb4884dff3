"""HTTP adapter of the CMP core (FastAPI). Thin: routes call learning/ and db/."""
