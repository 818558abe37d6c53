"""PAVER hooks."""
from .paver_visualization_hook import PaverVisualizationHook

__all__ = ['PaverVisualizationHook']
