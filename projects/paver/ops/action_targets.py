"""Sparse action targets from the evidence map (docs/method.md section 4).

Queries ``p_k = (x_bar, y_bar) + d_k * (-sin psi_bar, cos psi_bar)`` across
the vehicle width at every action state (LiDAR frame). A query is in range
when its cell-unit coordinates lie in ``[0, W) x [0, H)`` (the half-open BEV
range of the evidence map); out-of-range queries are dropped, never clamped.
"""
from typing import Sequence, Tuple

import numpy as np

from projects.paver.structures.bev_grid import BEVGrid, GridLike
from projects.paver.structures.conventions import OCCUPIED, UNKNOWN

__all__ = ['lateral_query_points', 'query_cells', 'action_targets']


def lateral_query_points(centers: np.ndarray, headings: np.ndarray,
                         lateral_offsets: Sequence[float]) -> np.ndarray:
    """K queries across the vehicle at each pose.

    Args:
        centers (np.ndarray): (..., 2) LiDAR-frame x, y, metres.
        headings (np.ndarray): (...) LiDAR-frame yaw, rad, CCW from +x.
        lateral_offsets (Sequence[float]): (K,) offsets ``d_k``, metres,
            positive to the left of the heading.

    Returns:
        np.ndarray: float64 (..., K, 2) LiDAR-frame query points, metres.
    """
    centers = np.asarray(centers, dtype=np.float64)
    headings = np.asarray(headings, dtype=np.float64)
    d = np.asarray(lateral_offsets, dtype=np.float64).reshape(-1)
    normal = np.stack([-np.sin(headings), np.cos(headings)], axis=-1)
    return centers[..., None, :] + d[:, None] * normal[..., None, :]


def query_cells(query_points: np.ndarray,
                bev_grid: GridLike) -> Tuple[np.ndarray, ...]:
    """Grid cells of queries and which of them are in range.

    Args:
        query_points (np.ndarray): (..., 2) LiDAR-frame x, y, metres.
        bev_grid (dict | BEVGrid): The BEV grid.

    Returns:
        tuple: ``rows`` (...) int64, ``cols`` (...) int64 (0 where out of
        range), ``in_range`` (...) bool. NaN queries are out of range.
    """
    q = np.asarray(query_points, dtype=np.float64)
    return BEVGrid.build(bev_grid).cell_indices(q[..., 0], q[..., 1])


def action_targets(
    evidence_map: np.ndarray, query_points: np.ndarray, bev_grid: GridLike
) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Risk / unknown ratios, validity and the corridor mask.

    ``r = |{k in V: E_k = OCCUPIED}| / |V|``, ``u = |{k in V: E_k =
    UNKNOWN}| / |V|`` with ``V`` the in-range queries of an entry; an entry
    with empty ``V`` is invalid and gets ``r = u = 0``.

    Args:
        evidence_map (np.ndarray): uint8 (H, W) UNKNOWN / FREE / OCCUPIED.
        query_points (np.ndarray): (S, T, K, 2) LiDAR-frame x, y, metres.
        bev_grid (dict | BEVGrid): The grid of ``evidence_map``; its
            ``bev_hw`` must be the map's shape.

    Returns:
        tuple: ``risk`` (S, T) float32 in [0, 1], ``unknown`` (S, T) float32
        in [0, 1], ``valid`` (S, T) bool, ``corridor_mask`` (H, W) bool (the
        union of the cells of every in-range query).
    """
    grid = BEVGrid.build(bev_grid)
    evidence_map = np.asarray(evidence_map)
    if evidence_map.shape != grid.bev_hw:
        raise ValueError(f'evidence_map has shape {evidence_map.shape}, its '
                         f'grid {grid} needs (H, W) = {grid.bev_hw}')
    q = np.asarray(query_points, dtype=np.float64)
    if q.ndim != 4 or q.shape[-1] != 2:
        raise ValueError(f'query_points must be (S, T, K, 2), got {q.shape}')
    rows, cols, in_range = query_cells(q, grid)
    values = evidence_map[rows, cols]  # (S, T, K); junk where out of range
    n_valid = in_range.sum(axis=-1)  # (S, T)
    n_occ = (in_range & (values == OCCUPIED)).sum(axis=-1)
    n_unk = (in_range & (values == UNKNOWN)).sum(axis=-1)
    denom = np.maximum(n_valid, 1)
    valid = n_valid > 0
    risk = np.where(valid, n_occ / denom, 0.0).astype(np.float32)
    unknown = np.where(valid, n_unk / denom, 0.0).astype(np.float32)
    corridor = np.zeros(evidence_map.shape, dtype=bool)
    corridor[rows[in_range], cols[in_range]] = True
    return risk, unknown, valid, corridor
