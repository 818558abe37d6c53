"""PAVER runner extensions: hooks, and checkpoint loading (which lives in
:mod:`projects.paver.transfer.checkpoint_io`)."""
from ..transfer.checkpoint_io import allow_runner_checkpoints  # noqa: F401
from .atomic_local_backend import PaverAtomicLocalBackend  # noqa: F401
from .hooks import (PaverCheckpointHook, PaverRandomStateHook,
                    PaverVisualizationHook)
from .runner import PaverEpochBasedTrainLoop  # noqa: F401

__all__ = [
    'PaverAtomicLocalBackend', 'PaverCheckpointHook',
    'PaverEpochBasedTrainLoop', 'PaverRandomStateHook',
    'PaverVisualizationHook', 'allow_runner_checkpoints'
]
