"""PAVER datasets and data transforms."""
from . import samplers, transforms  # noqa: F401
from .paver_nuscenes_dataset import VAD_CAMERA_ORDER, PaverNuScenesDataset

__all__ = ['PaverNuScenesDataset', 'VAD_CAMERA_ORDER']
