"""PAVER datasets and data transforms."""
from . import samplers, transforms  # noqa: F401
from .paver_b2d_dataset import PaverB2DDataset
from .paver_nuscenes_dataset import VAD_CAMERA_ORDER, PaverNuScenesDataset

__all__ = ['PaverNuScenesDataset', 'PaverB2DDataset', 'VAD_CAMERA_ORDER']
