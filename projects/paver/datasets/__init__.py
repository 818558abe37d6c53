"""PAVER datasets and data transforms."""
from . import samplers, transforms  # noqa: F401
from .paver_b2d_dataset import PaverB2DDataset
from .paver_base_dataset import PaverBaseDataset
from .paver_nuscenes_dataset import VAD_CAMERA_ORDER, PaverNuScenesDataset

__all__ = [
    'PaverBaseDataset', 'PaverNuScenesDataset', 'PaverB2DDataset',
    'VAD_CAMERA_ORDER'
]
