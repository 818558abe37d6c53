"""LiDAR sweep -> UNKNOWN / FREE / OCCUPIED evidence map on the BEV grid."""
from typing import Any, Sequence, Tuple

import numpy as np
from mmcv.transforms import BaseTransform
from mmdet3d.registry import TRANSFORMS

from projects.paver.ops.evidence_map import build_evidence_map

__all__ = ['LidarEvidenceTransform', 'points_to_numpy']


def points_to_numpy(points: Any) -> np.ndarray:
    """``points`` as a (N, C) numpy array.

    Args:
        points: mmdet3d ``LiDARPoints`` (or any object with a ``tensor``
            attribute), a torch tensor, or an array-like of shape (N, C).

    Returns:
        np.ndarray: (N, C), C >= 3 (x, y, z first), the points' own dtype.
    """
    data = getattr(points, 'tensor', points)
    if hasattr(data, 'detach'):  # torch.Tensor
        data = data.detach().cpu().numpy()
    arr = np.asarray(data)
    if arr.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ValueError("results['points'] must be (N, >=3) x, y, z, ..., "
                         f'got shape {arr.shape}')
    return arr


@TRANSFORMS.register_module()
class LidarEvidenceTransform(BaseTransform):
    """Occupancy evidence from one LiDAR sweep by exact 2D ray traversal.

    All cells start UNKNOWN; the ray from the sensor to every valid return
    frees the cells it crosses (Amanatides & Woo, exact, in cell units);
    ground returns also free their endpoint cell; obstacle endpoints inside
    the grid become OCCUPIED. The obstacle test is against a local ground
    estimate (slope-limited lower envelope of the lowest returns), not a
    fixed height. See :mod:`projects.paver.ops.evidence_map` for the rules
    and :func:`~projects.paver.ops.evidence_map.classify_returns` for why
    each default below was chosen.

    Required keys:
        - points (LiDARPoints | np.ndarray): (N, >=3) x, y, z, ... LiDAR
          frame, metres.

    Added keys:
        - evidence_map (np.ndarray): uint8 (H, W), rows y / columns x, values
          UNKNOWN = 0, FREE = 1, OCCUPIED = 2.

    Args:
        point_cloud_range (Sequence[float]): BEV range, LiDAR frame, metres,
            ``(x_min, y_min, z_min, x_max, y_max, z_max)``; z is not used.
        bev_hw (Sequence[int]): Grid ``(H, W)``: (100, 100) Tiny, (200, 200)
            Base.
        sensor_origin (tuple[float, float]): Ray origin, LiDAR frame, metres
            (the LiDAR itself).
        min_range (float): Returns closer than this (xy, metres) are roof /
            near-zero self-returns (25 % of the demo sweep).
        self_box (tuple[float]): Ego footprint ``(x_min, y_min, x_max,
            y_max)``, LiDAR frame, metres; returns inside are dropped.
        obstacle_height (float): Height above the local ground, metres, above
            which a return is an obstacle.
        max_height (float): Returns higher than this above the local ground
            (overhangs) are dropped, ray included.
        ground_cell (float): Side of a ground-estimate cell, metres.
        ground_max_slope (float): Fastest ground rise, metres per metre.
        ground_margin (float): Ground grid extends the BEV range by this,
            metres.
    """

    def __init__(self,
                 point_cloud_range: Sequence[float] = (-15.0, -30.0, -2.0,
                                                       15.0, 30.0, 2.0),
                 bev_hw: Sequence[int] = (100, 100),
                 sensor_origin: Tuple[float, float] = (0.0, 0.0),
                 min_range: float = 2.0,
                 self_box: Tuple[float, float, float,
                                 float] = (-1.0, -1.8, 1.0, 2.7),
                 obstacle_height: float = 0.3,
                 max_height: float = 2.0,
                 ground_cell: float = 1.0,
                 ground_max_slope: float = 0.06,
                 ground_margin: float = 10.0) -> None:
        self.point_cloud_range = tuple(float(v) for v in point_cloud_range)
        self.bev_hw = tuple(int(v) for v in bev_hw)
        self.sensor_origin = tuple(float(v) for v in sensor_origin)
        self.classify_kwargs = dict(
            min_range=float(min_range),
            self_box=tuple(float(v) for v in self_box),
            obstacle_height=float(obstacle_height),
            max_height=float(max_height),
            ground_cell=float(ground_cell),
            ground_max_slope=float(ground_max_slope),
            ground_margin=float(ground_margin))
        # Fail at build time, not in a worker: run once on no points.
        build_evidence_map(
            np.zeros((0, 3), np.float32), self.point_cloud_range,
            self.bev_hw, sensor_origin=self.sensor_origin,
            **self.classify_kwargs)

    def transform(self, results: dict) -> dict:
        """Add ``evidence_map`` (H, W) uint8 to ``results``."""
        if 'points' not in results:
            raise KeyError("LidarEvidenceTransform needs results['points'] "
                           '(run LoadPointsFromFile first)')
        points = points_to_numpy(results['points'])
        results['evidence_map'] = build_evidence_map(
            points,
            self.point_cloud_range,
            self.bev_hw,
            sensor_origin=self.sensor_origin,
            **self.classify_kwargs)
        return results

    def __repr__(self) -> str:
        opts = ', '.join(f'{k}={v}' for k, v in self.classify_kwargs.items())
        return (f'{self.__class__.__name__}(point_cloud_range='
                f'{self.point_cloud_range}, bev_hw={self.bev_hw}, '
                f'sensor_origin={self.sensor_origin}, {opts})')
