"""PAVER plugin: importing this package registers every PAVER module into the
mmdet3d registries (use ``custom_imports=dict(imports=['projects.paver'])``)."""
from . import datasets, engine, evaluation, models, ops  # noqa: F401

__version__ = '0.1.0'
