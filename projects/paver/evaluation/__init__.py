"""PAVER evaluation."""
from .paver_metric import PaverMetric  # noqa: F401
