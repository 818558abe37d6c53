"""LiDAR sweep -> UNKNOWN / FREE / OCCUPIED evidence map on the BEV grid."""
from typing import Any, Tuple

import numpy as np
from mmcv.transforms import BaseTransform

from mmdet3d.registry import TRANSFORMS
from projects.paver.ops.evidence_map import build_evidence_map
from projects.paver.ops.return_rules import ReturnRules, RulesLike
from projects.paver.structures.bev_grid import BEVGrid, GridLike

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
    and :class:`~projects.paver.ops.return_rules.ReturnRules` for why each
    default was chosen.

    Required keys:
        - points (LiDARPoints | np.ndarray): (N, >=3) x, y, z, ... LiDAR
          frame, metres.

    Added keys:
        - evidence_map (np.ndarray): uint8 (H, W), rows y / columns x, values
          UNKNOWN = 0, FREE = 1, OCCUPIED = 2.
        - bev_grid (dict): ``dict(point_cloud_range=[6], bev_hw=[H, W])``,
          the grid of the map (later steps and the model check theirs
          against it).

    Args:
        bev_grid (dict | BEVGrid): The BEV grid, ``dict(point_cloud_range=
            (6 values, LiDAR frame, m), bev_hw=(H, W))``; z is not used.
            Configs pass the model's ``bev_grid``.
        sensor_origin (tuple[float, float]): Ray origin, LiDAR frame, metres
            (the LiDAR itself).
        rules (ReturnRules | dict, optional): Valid-return and ground rules,
            e.g. ``dict(obstacle_height=0.25)`` (fields of
            :class:`~projects.paver.ops.return_rules.ReturnRules`: min_range,
            self_box, obstacle_height, max_height, ground_cell,
            ground_max_slope, ground_margin); None: the defaults.
    """

    def __init__(self,
                 bev_grid: GridLike,
                 sensor_origin: Tuple[float, float] = (0.0, 0.0),
                 rules: RulesLike = None) -> None:
        self.bev_grid = BEVGrid.build(bev_grid)
        self.sensor_origin = tuple(float(v) for v in sensor_origin)
        self.rules = ReturnRules.build(rules)
        # Fail at build time, not in a worker: run once on no points.
        build_evidence_map(
            np.zeros((0, 3), np.float32),
            self.bev_grid,
            sensor_origin=self.sensor_origin,
            rules=self.rules)

    def transform(self, results: dict) -> dict:
        """Add ``evidence_map`` (H, W) uint8 and its ``bev_grid``."""
        if 'points' not in results:
            raise KeyError("LidarEvidenceTransform needs results['points'] "
                           '(run LoadPointsFromFile first)')
        points = points_to_numpy(results['points'])
        results['evidence_map'] = build_evidence_map(
            points,
            self.bev_grid,
            sensor_origin=self.sensor_origin,
            rules=self.rules)
        results['bev_grid'] = self.bev_grid.to_dict()
        return results

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(bev_grid={self.bev_grid}, '
                f'sensor_origin={self.sensor_origin}, rules={self.rules})')
