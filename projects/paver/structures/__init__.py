"""Plain data shared by every PAVER module: the BEV grid, camera orders,
evidence codes and the target field table."""
from .bev_grid import BEVGrid
from .conventions import (B2D_CAMERA_ORDER, EVIDENCE_NAMES, FREE,
                          NOMINAL_LIDAR2EGO, OCCUPIED, UNKNOWN,
                          VAD_CAMERA_ORDER)

__all__ = [
    'BEVGrid', 'VAD_CAMERA_ORDER', 'B2D_CAMERA_ORDER', 'UNKNOWN', 'FREE',
    'OCCUPIED', 'EVIDENCE_NAMES', 'NOMINAL_LIDAR2EGO'
]
