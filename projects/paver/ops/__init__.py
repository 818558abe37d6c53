"""PAVER ops."""
