"""Dataset converters: raw datasets to the info files PAVER's datasets read
(the library side of ``tools/create_data.py``).

:mod:`.vad_nuscenes_converter` writes VAD-format nuScenes infos through
nuscenes-devkit. No torch, no OpenMMLab.
"""
from .vad_nuscenes_converter import NUSCENES_TABLES, convert_nuscenes

__all__ = ['convert_nuscenes', 'NUSCENES_TABLES']
