"""PAVER models: BEV encoder, PAVER head and the pretraining detector."""
from . import initializers  # noqa: F401
from . import detectors, encoders, heads, layers  # noqa: F401
