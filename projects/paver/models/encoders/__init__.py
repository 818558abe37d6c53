"""PAVER models encoders."""
