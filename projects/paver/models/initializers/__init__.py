"""Weight initialisers for downstream models (``init_cfg``)."""
from .paver_pretrained_init import PaverPretrainedInit, load_encoder_weights

__all__ = ['PaverPretrainedInit', 'load_encoder_weights']
