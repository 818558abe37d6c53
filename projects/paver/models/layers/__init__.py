"""PAVER models layers."""
