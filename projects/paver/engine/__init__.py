"""PAVER runner extensions (hooks)."""
from .hooks import PaverVisualizationHook  # noqa: F401

__all__ = ['PaverVisualizationHook']
