"""PAVER hooks."""
from .paver_checkpoint_hook import PaverCheckpointHook
from .paver_random_state_hook import PaverRandomStateHook
from .paver_visualization_hook import PaverVisualizationHook

__all__ = [
    'PaverCheckpointHook', 'PaverRandomStateHook', 'PaverVisualizationHook'
]
