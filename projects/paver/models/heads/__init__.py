"""PAVER models heads."""
