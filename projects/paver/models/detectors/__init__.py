"""PAVER models detectors."""
