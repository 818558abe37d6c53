"""Risk / unknown targets of the sampled actions (docs/method.md,
section 4)."""
from typing import Optional, Sequence

import numpy as np
from mmcv.transforms import BaseTransform

from mmdet3d.registry import TRANSFORMS
from projects.paver.ops.action_targets import (action_targets,
                                               lateral_query_points)
from projects.paver.structures.bev_grid import BEVGrid, GridLike

__all__ = ['PaverActionTargets']


@TRANSFORMS.register_module()
class PaverActionTargets(BaseTransform):
    """K lateral queries per action state read from the evidence map.

    ``p_k = (x_bar, y_bar) + d_k (-sin psi_bar, cos psi_bar)``; queries
    outside the BEV range are dropped (not clamped); ``risk`` / ``unknown``
    are the OCCUPIED / UNKNOWN shares of the in-range queries; an entry with
    none in range is invalid (``r = u = 0``, excluded from the loss); the
    corridor mask is the union of the cells of every in-range query.

    Required keys:
        - evidence_map (np.ndarray): uint8 (H, W) (LidarEvidenceTransform).
        - action_centers (np.ndarray): (S, T, 2) LiDAR frame, metres.
        - action_headings (np.ndarray): (S, T) LiDAR-frame yaw, rad.
        - bev_grid (dict, optional): the evidence map's grid
          (LidarEvidenceTransform); must equal this step's.

    Added keys:
        - query_points (np.ndarray): float32 (S, T, K, 2) LiDAR frame, m.
        - risk_target (np.ndarray): float32 (S, T) in [0, 1].
        - unknown_target (np.ndarray): float32 (S, T) in [0, 1].
        - target_valid (np.ndarray): bool (S, T).
        - corridor_mask (np.ndarray): bool (H, W).
        - bev_grid (dict): the grid of the targets, ``dict(point_cloud_range=
          [6], bev_hw=[H, W])`` (the detector checks it against its own).

    Args:
        bev_grid (dict | BEVGrid): The grid of the evidence map,
            ``dict(point_cloud_range=(6 values, LiDAR frame, m), bev_hw=(H,
            W))``. Configs pass the model's ``bev_grid``.
        lateral_offsets (Sequence[float], optional): ``d_k`` in metres,
            positive to the left of the heading. None: ``num_queries``
            offsets evenly spanning ``ego_width`` (0 included for odd K).
        num_queries (int): K when ``lateral_offsets`` is None.
        ego_width (float): Vehicle width, metres (nuScenes ego 1.73 m).
    """

    def __init__(self,
                 bev_grid: GridLike,
                 lateral_offsets: Optional[Sequence[float]] = None,
                 num_queries: int = 5,
                 ego_width: float = 1.73) -> None:
        self.bev_grid = BEVGrid.build(bev_grid)
        if lateral_offsets is None:
            if num_queries < 1 or not ego_width >= 0:
                raise ValueError('need num_queries >= 1 and ego_width >= 0, '
                                 f'got {num_queries}, {ego_width}')
            offsets = np.linspace(-ego_width / 2, ego_width / 2, num_queries)
            if num_queries == 1:
                offsets = np.zeros(1)
        else:
            offsets = np.asarray(lateral_offsets, dtype=np.float64).ravel()
            if offsets.size == 0 or not np.isfinite(offsets).all():
                raise ValueError('lateral_offsets must be finite and '
                                 f'non-empty, got {lateral_offsets!r}')
        self.lateral_offsets = tuple(float(d) for d in offsets)

    def transform(self, results: dict) -> dict:
        """Add ``query_points``, ``risk_target``, ``unknown_target``,
        ``target_valid``, ``corridor_mask`` and ``bev_grid``."""
        for key in ('evidence_map', 'action_centers', 'action_headings'):
            if key not in results:
                raise KeyError(f"PaverActionTargets needs results['{key}'] "
                               '(LidarEvidenceTransform and ActionSampler '
                               'first)')
        if results.get('bev_grid') is not None:
            self.bev_grid.check_equal(
                results['bev_grid'], 'PaverActionTargets.bev_grid',
                "results['bev_grid'] (the evidence map's)")
        centers = np.asarray(results['action_centers'], dtype=np.float64)
        headings = np.asarray(results['action_headings'], dtype=np.float64)
        if centers.ndim != 3 or centers.shape[-1] != 2 or \
                headings.shape != centers.shape[:2]:
            raise ValueError("results['action_centers'] must be (S, T, 2) "
                             "and results['action_headings'] (S, T), got "
                             f'{centers.shape} and {headings.shape}')
        queries = lateral_query_points(centers, headings, self.lateral_offsets)
        risk, unknown, valid, corridor = action_targets(
            results['evidence_map'], queries, self.bev_grid)
        results['query_points'] = queries.astype(np.float32)
        results['risk_target'] = risk
        results['unknown_target'] = unknown
        results['target_valid'] = valid
        results['corridor_mask'] = corridor
        results['bev_grid'] = self.bev_grid.to_dict()
        return results

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(bev_grid={self.bev_grid}, '
                f'lateral_offsets={self.lateral_offsets})')
