"""PAVER runner extensions: hooks, and checkpoint loading (which lives in
:mod:`projects.paver.transfer.checkpoint_io`)."""
from ..transfer.checkpoint_io import allow_runner_checkpoints  # noqa: F401
from .atomic_local_backend import PaverAtomicLocalBackend  # noqa: F401
from .hooks import PaverVisualizationHook  # noqa: F401
from .runner import PaverEpochBasedTrainLoop  # noqa: F401

__all__ = [
    'PaverAtomicLocalBackend', 'PaverEpochBasedTrainLoop',
    'PaverVisualizationHook', 'allow_runner_checkpoints'
]
