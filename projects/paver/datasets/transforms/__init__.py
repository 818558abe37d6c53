"""PAVER data transforms."""
from .paver_multi_view_scale_pad import PaverMultiViewScalePad
from .paver_pack_3d_inputs import PaverPack3DInputs

__all__ = ['PaverMultiViewScalePad', 'PaverPack3DInputs']
