"""PAVER runner extensions: hooks and checkpoint loading."""
from .hooks import PaverVisualizationHook  # noqa: F401
from .runner_checkpoints import allow_runner_checkpoints  # noqa: F401

__all__ = ['PaverVisualizationHook', 'allow_runner_checkpoints']
