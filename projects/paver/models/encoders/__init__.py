"""PAVER models encoders."""
from .paver_bev_encoder import PaverBEVEncoder
from .paver_bevformer_encoder import PaverBEVFormerEncoder
from .paver_bevformer_layer import PaverBEVFormerLayer
from .paver_perception_transformer import PaverPerceptionTransformer

__all__ = [
    'PaverBEVEncoder', 'PaverBEVFormerEncoder', 'PaverBEVFormerLayer',
    'PaverPerceptionTransformer'
]
