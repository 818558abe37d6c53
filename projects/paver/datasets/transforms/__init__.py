"""PAVER datasets transforms."""
