"""PAVER models encoders."""
from .paver_bev_head import PaverBEVHead
from .paver_bevformer_encoder import PaverBEVFormerEncoder
from .paver_bevformer_layer import PaverBEVFormerLayer
from .paver_perception_transformer import PaverPerceptionTransformer

__all__ = [
    'PaverBEVHead', 'PaverBEVFormerEncoder', 'PaverBEVFormerLayer',
    'PaverPerceptionTransformer'
]
