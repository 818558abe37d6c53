"""Conventions every PAVER module shares: camera orders, evidence codes and
the nominal nuScenes LiDAR mount (docs/method.md, sections 1 and 3).

Plain Python and numpy only, so that tools can read these facts without
importing mmdet3d.
"""
from typing import Tuple

import numpy as np

#: VAD's nuScenes camera order. The rows of ``cams_embeds`` follow the order
#: the cameras are fed in, so a pretrained encoder is tied to it.
VAD_CAMERA_ORDER: Tuple[str, ...] = ('CAM_FRONT', 'CAM_FRONT_RIGHT',
                                     'CAM_FRONT_LEFT', 'CAM_BACK',
                                     'CAM_BACK_LEFT', 'CAM_BACK_RIGHT')

#: Bench2DriveZoo's camera order (``CAMERAS`` of its
#: ``mmcv/datasets/prepare_B2D.py``; its datasets iterate ``info['sensors']``
#: in this order). Front-left comes before front-right, unlike VAD's order.
B2D_CAMERA_ORDER: Tuple[str, ...] = ('CAM_FRONT', 'CAM_FRONT_LEFT',
                                     'CAM_FRONT_RIGHT', 'CAM_BACK',
                                     'CAM_BACK_LEFT', 'CAM_BACK_RIGHT')

#: Evidence map codes, uint8 (docs/method.md, section 3).
UNKNOWN: int = 0
FREE: int = 1
OCCUPIED: int = 2
EVIDENCE_NAMES: Tuple[str, ...] = ('unknown', 'free', 'occupied')

#: Nominal nuScenes LIDAR_TOP -> ego transform, (4, 4) float64: ego +x
#: (forward) is LiDAR +y, the sensor sits 0.94 m ahead of the rear axle and
#: 1.84 m above the ground. Only used where a sample carries no
#: ``lidar2ego`` of its own (synthetic inputs, figures of bare arrays).
NOMINAL_LIDAR2EGO = np.array([[0., 1., 0., 0.94], [-1., 0., 0., 0.],
                              [0., 0., 1., 1.84], [0., 0., 0., 1.]])
NOMINAL_LIDAR2EGO.setflags(write=False)
