"""Load a Bench2Drive ``.laz`` sweep into the infos' LiDAR frame."""
import os.path as osp

import numpy as np
from mmcv.transforms import BaseTransform

from mmdet3d.registry import TRANSFORMS
from mmdet3d.structures.points import get_points_type
from projects.paver.structures.carla_frames import laz_to_lidar


@TRANSFORMS.register_module()
class PaverLoadB2DPoints(BaseTransform):
    """Read a Bench2Drive sweep and put it into the LiDAR frame of the infos.

    Bench2Drive stores each sweep as LAS/LAZ (``laspy`` with its ``lazrs``
    backend) in CARLA's left-handed ego frame (x forward, y right, z up,
    the sensor's points shifted by its mount). The points are mirrored into
    the right-handed ego frame and taken through ``inv(lidar2ego)``:
    ``p = inv(lidar2ego) @ diag(1, -1, 1, 1) @ p_laz``
    (:func:`~projects.paver.structures.carla_frames.laz_to_lidar`), the frame
    that the infos' ``lidar2img`` and the BEV grid use (+x right, +y
    forward, +z up; docs/bench2drive.md).

    Required Keys:

    - lidar_points (dict): ``lidar_path`` (str), or ``lidar_path`` (str).
    - lidar2ego (np.ndarray): (4, 4) the infos' right-handed
      ``sensors['LIDAR_TOP']['lidar2ego']``.

    Added Keys:

    - points (LiDARPoints): (N, 3) float32 x, y, z, LiDAR frame, metres (as
      mmdet3d's ``LoadPointsFromFile`` adds them; Bench2Drive's files hold
      no intensity).

    Args:
        coord_type (str): mmdet3d points type; 'LIDAR'.

    Raises:
        FileNotFoundError: naming the sweep and the frame token.
        KeyError: when the results carry no ``lidar2ego``.
        ValueError: naming the file (unreadable LAZ, no lazrs backend) or a
            ``lidar2ego`` that is not a finite 4x4.
    """

    def __init__(self, coord_type: str = 'LIDAR') -> None:
        self.coord_type = coord_type
        self._points_class = get_points_type(coord_type)

    def _read(self, path: str, token: str) -> np.ndarray:
        import laspy
        if not osp.isfile(path):
            raise FileNotFoundError(
                f'LiDAR sweep of frame {token} not found: {path}')
        try:
            las = laspy.read(path)
        except Exception as err:  # laspy raises its own and OSError types
            hint = ''
            if 'LazBackend' in str(err) or 'decompress' in str(err):
                hint = ' (install the lazrs backend: pip install lazrs)'
            raise ValueError(f'frame {token}: cannot read the LiDAR sweep '
                             f'{path}: {err}{hint}') from None
        # Scaled coordinates (metres); LAS stores integers and a 1 mm scale.
        return np.stack([las.x, las.y, las.z], axis=1).astype(np.float64)

    def transform(self, results: dict) -> dict:
        """Add ``points`` (N, 3) in the infos' LiDAR frame."""
        token = str(results.get('token', '?'))
        lidar = results.get('lidar_points') or {}
        path = lidar.get('lidar_path', results.get('lidar_path'))
        if path is None:
            raise KeyError(f"frame {token}: PaverLoadB2DPoints needs "
                           "results['lidar_points']['lidar_path']")
        if 'lidar2ego' not in results:
            raise KeyError(f"frame {token}: PaverLoadB2DPoints needs "
                           "results['lidar2ego'] (the infos' LIDAR_TOP "
                           'lidar2ego) to put the sweep into the LiDAR frame')
        lidar2ego = np.asarray(results['lidar2ego'], np.float64)
        if lidar2ego.shape != (4, 4) or not np.all(np.isfinite(lidar2ego)):
            raise ValueError(f"frame {token}: results['lidar2ego'] must be a "
                             f'finite 4x4 matrix, got shape {lidar2ego.shape}')
        laz = self._read(path, token)
        to_lidar = laz_to_lidar(lidar2ego)
        points = laz @ to_lidar[:3, :3].T + to_lidar[:3, 3]
        results['points'] = self._points_class(
            points.astype(np.float32), points_dim=3)
        return results

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}(coord_type={self.coord_type!r})'
