"""Bench2Drive (CARLA) frames and how Bench2DriveZoo turns them right-handed.

Everything Bench2Drive records is in CARLA's (Unreal Engine's) left-handed
convention: +x forward, +y right, +z up, for the world, the ego vehicle and
every sensor (a camera's own frame too: +x along the optical axis). The
matrices below are the ones Bench2DriveZoo's ``mmcv/datasets/prepare_B2D.py``
applies to write its right-handed, nuScenes-style ``b2d_infos_*.pkl``; PAVER's
converter applies the same ones, and PAVER's LiDAR loader derives its point
transform from them (docs/bench2drive.md explains each step).

numpy only.
"""
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    'LEFT2RIGHT', 'CAMERA_TO_UE4', 'INFO_LIDAR_TO_RIGHT_HANDED',
    'LEFT_HANDED_TO_INFO_LIDAR', 'carla_matrix', 'carla_intrinsic',
    'laz_to_lidar'
]


def _frozen(mat: Sequence[Sequence[float]]) -> np.ndarray:
    arr = np.array(mat, dtype=np.float64)
    arr.setflags(write=False)
    return arr


#: (4, 4) the y flip between CARLA's left-handed frames and their
#: right-handed mirror images (x forward, y LEFT, z up). prepare_B2D.py's
#: ``left2right``; it is its own inverse, so a CARLA pose ``A2B`` becomes
#: ``LEFT2RIGHT @ A2B @ LEFT2RIGHT``.
LEFT2RIGHT = _frozen(np.diag([1.0, -1.0, 1.0, 1.0]))

#: (4, 4) standard (OpenCV) camera coordinates (x right, y down, z along the
#: optical axis) -> CARLA camera coordinates (x along the axis, y right,
#: z up). prepare_B2D.py's ``stand_to_ue4_rotate``; the infos' ``cam2ego`` is
#: ``LEFT2RIGHT @ cam2ego_raw @ CAMERA_TO_UE4``.
CAMERA_TO_UE4 = _frozen([[0, 0, 1, 0], [1, 0, 0, 0], [0, -1, 0, 0],
                         [0, 0, 0, 1]])

#: (4, 4) the infos' LiDAR frame (nuScenes style: x right, y forward, z up)
#: -> the right-handed mirror of the CARLA LiDAR frame (x forward, y left):
#: a -90 degree yaw. prepare_B2D.py's ``lidar_to_righthand_ego``; the infos'
#: ``lidar2ego`` is ``LEFT2RIGHT @ lidar2ego_raw @ LEFT2RIGHT @
#: INFO_LIDAR_TO_RIGHT_HANDED``.
INFO_LIDAR_TO_RIGHT_HANDED = _frozen([[0, 1, 0, 0], [-1, 0, 0, 0],
                                      [0, 0, 1, 0], [0, 0, 0, 1]])

#: (4, 4) the CARLA (left-handed) LiDAR frame -> the infos' LiDAR frame:
#: swaps x and y (forward becomes +y, right becomes +x). prepare_B2D.py's
#: ``lefthand_ego_to_lidar``; the infos' ``world2lidar`` is
#: ``LEFT_HANDED_TO_INFO_LIDAR @ world2lidar_raw @ LEFT2RIGHT``. It equals
#: ``inv(INFO_LIDAR_TO_RIGHT_HANDED) @ LEFT2RIGHT``, so ``lidar2ego`` and
#: ``world2lidar`` name the same LiDAR frame.
LEFT_HANDED_TO_INFO_LIDAR = _frozen([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0],
                                     [0, 0, 0, 1]])


def carla_matrix(location: ArrayLike, rotation: ArrayLike) -> np.ndarray:
    """CARLA's ``Transform.get_matrix()``: local -> parent, left-handed.

    Args:
        location (array-like): (x, y, z), metres, parent frame.
        rotation (array-like): (pitch, roll, yaw), degrees, in that order
            (Bench2Drive's ``get_matrix`` and its anno files' ``rotation``).

    Returns:
        np.ndarray: (4, 4) float64.
    """
    pitch, roll, yaw = np.radians(np.asarray(rotation, np.float64))
    cy, sy, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    mat = np.eye(4)
    mat[:3, :3] = [[cp * cy, cy * sp * sr - sy * cr, -cy * sp * cr - sy * sr],
                   [sy * cp, sy * sp * sr + cy * cr, -sy * sp * cr + cy * sr],
                   [sp, -cp * sr, cp * cr]]
    mat[:3, 3] = np.asarray(location, np.float64)
    return mat


def carla_intrinsic(width: int, height: int, fov_deg: float) -> np.ndarray:
    """Pinhole intrinsics of a CARLA camera (Bench2Drive's
    ``build_projection_matrix``): focal ``width / (2 tan(fov / 2))``, principal
    point at the image centre.

    Returns:
        np.ndarray: (3, 3) float64, pixels.
    """
    focal = width / (2.0 * np.tan(np.radians(fov_deg) / 2.0))
    return np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0],
                     [0.0, 0.0, 1.0]])


def laz_to_lidar(lidar2ego: ArrayLike,
                 left2right: ArrayLike = LEFT2RIGHT) -> np.ndarray:
    """Transform of Bench2Drive's ``lidar/*.laz`` points into the infos'
    LiDAR frame.

    Bench2Drive's collector (``tools/data_collect.py``,
    ``lidar_to_ego_coordinate``) stores the points in the left-handed CARLA
    ego frame (the sensor's points shifted by its mount, x forward, y right).
    ``left2right`` mirrors them into the right-handed ego frame of the infos;
    ``inv(lidar2ego)`` (the infos' right-handed LiDAR -> ego) takes them on
    into the LiDAR frame that ``lidar2img`` and the BEV grid use:
    ``p_lidar = inv(lidar2ego) @ LEFT2RIGHT @ p_laz``.

    Args:
        lidar2ego (array-like): (4, 4) the infos' ``sensors['LIDAR_TOP']
            ['lidar2ego']`` (right-handed).
        left2right (array-like): (4, 4) the handedness flip; only the tests
            pass the identity, to show that the mirrored conversion fails.

    Returns:
        np.ndarray: (4, 4) float64, homogeneous ``p_lidar = T @ p_laz``.
    """
    return np.linalg.inv(np.asarray(lidar2ego, np.float64)) @ np.asarray(
        left2right, np.float64)
