"""PAVER datasets and data transforms."""
from . import transforms  # noqa: F401
