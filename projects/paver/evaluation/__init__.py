"""PAVER evaluation."""
