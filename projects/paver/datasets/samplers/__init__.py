"""PAVER data samplers."""
from .paver_epoch_sampler import PaverEpochSampler, split_epoch_index

__all__ = ['PaverEpochSampler', 'split_epoch_index']
