"""PAVER training loops."""
from .paver_epoch_based_train_loop import PaverEpochBasedTrainLoop

__all__ = ['PaverEpochBasedTrainLoop']
