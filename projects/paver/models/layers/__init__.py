"""PAVER models layers."""
from .paver_ms_deformable_attention_3d import PaverMSDeformableAttention3D
from .paver_spatial_cross_attention import PaverSpatialCrossAttention
from .paver_temporal_self_attention import PaverTemporalSelfAttention

__all__ = [
    'PaverMSDeformableAttention3D', 'PaverSpatialCrossAttention',
    'PaverTemporalSelfAttention'
]
