"""LiDAR evidence map: which returns cast a ray, and the map they trace.

Grid (docs/method.md section 1, ``projects.paver.structures.BEVGrid``): LiDAR
frame, +x right, +y forward; array ``(H, W)``, rows index y, columns index x;
cell ``(row, col)`` covers the half-open box
``[x_min + col * dx, x_min + (col + 1) * dx) x [y_min + row * dy, ...)`` with
``dx = (x_max - x_min) / W``, ``dy = (y_max - y_min) / H``.

Classification (:func:`classify_returns`): a return casts a ray when it is
finite, at least ``min_range`` from the sensor, outside the ego's footprint
and at most ``max_height`` above the local ground
(:mod:`~projects.paver.ops.ground_estimate`); above ``obstacle_height`` it is
an obstacle, else ground (:class:`~projects.paver.ops.return_rules.
ReturnRules`). Its endpoint is converted to cell units, ``u = (x - x_min) /
(x_max - x_min) * W`` and ``v = (y - y_min) / (y_max - y_min) * H``
(:meth:`BEVGrid.to_cell_units`, the kernels use the same expression; the
division before the multiplication keeps the nuScenes sensor origin exactly
on the cell corner ``(50, 50)`` / ``(100, 100)``).

Traversal and marking (:mod:`~projects.paver.ops.ray_traversal`): every cast
ray frees the cells it crosses, exactly; a ground return also frees its
endpoint cell; obstacle endpoints inside the grid become OCCUPIED.
:func:`build_evidence_map` runs both steps in one numba call.
"""
import math
from typing import NamedTuple, Sequence, Tuple, Union

import numpy as np
from numba import njit

from projects.paver.structures.bev_grid import BEVGrid, GridLike
from projects.paver.structures.conventions import FREE, OCCUPIED, UNKNOWN
from .ground_estimate import ground_grid_shape, slope_limited_envelope
from .ray_traversal import (RETURN_GROUND, RETURN_OBSTACLE, RETURN_SKIP,
                            trace_evidence, trace_rays)
from .return_rules import KernelRules, ReturnRules, RulesLike

__all__ = [
    'UNKNOWN', 'FREE', 'OCCUPIED', 'RETURN_SKIP', 'RETURN_GROUND',
    'RETURN_OBSTACLE', 'ReturnRules', 'trace_evidence', 'classify_returns',
    'build_evidence_map'
]

ArrayLike = Union[np.ndarray, Sequence[Sequence[float]]]


class GridFrame(NamedTuple):
    """The BEV grid as the numba kernels read it: bounds in metres (LiDAR
    frame) and ``(h, w)`` cells."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float
    h: int
    w: int


@njit(cache=True, nogil=True)
def _usable_returns(points: np.ndarray, frame: GridFrame,
                    sensor_xy: Tuple[float, float], rules: KernelRules):
    """First pass: the usable returns (finite, beyond ``min_range``, outside
    the self box), in input order, and the lowest z per ground cell.

    Returns:
        tuple: ``idx`` int32 (M,) indices of the usable returns, ``gk``
        int32 (M,) their flat ground cell, ``lowest`` float64 (rows * cols,)
        lowest z per ground cell (inf where none).
    """
    n = points.shape[0]
    grows, gcols = rules.ground_rows, rules.ground_cols
    box = rules.self_box
    ox, oy = sensor_xy
    gx_min = frame.x_min - rules.ground_margin
    gy_min = frame.y_min - rules.ground_margin
    inv_gcell = 1.0 / rules.ground_cell
    min_r2 = rules.min_range * rules.min_range
    # Returns beyond the ground grid read its nearest border cell but do not
    # shape it: they cannot be OCCUPIED, their ground only decides whether
    # the ray is cast.
    idx = np.empty(n, dtype=np.int32)
    gk = np.empty(n, dtype=np.int32)
    lowest = np.full(grows * gcols, np.inf)
    m = 0
    for i in range(n):
        x = float(points[i, 0])
        y = float(points[i, 1])
        z = float(points[i, 2])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        ddx = x - ox
        ddy = y - oy
        if ddx * ddx + ddy * ddy < min_r2:
            continue  # roof / near-zero returns
        if box[0] <= x <= box[2] and box[1] <= y <= box[3]:
            continue  # ego body footprint
        fc = (x - gx_min) * inv_gcell
        fr = (y - gy_min) * inv_gcell
        on_grid = 0.0 <= fc < gcols and 0.0 <= fr < grows
        fc = min(max(fc, 0.0), gcols - 1.0)
        fr = min(max(fr, 0.0), grows - 1.0)
        k = int(fr) * gcols + int(fc)
        idx[m] = i
        gk[m] = k
        m += 1
        if on_grid:
            lowest[k] = min(lowest[k], z)  # branch-free: faster
    return idx[:m], gk[:m], lowest


@njit(cache=True, nogil=True)
def _cast_returns(points: np.ndarray, idx: np.ndarray, gk: np.ndarray,
                  ground_flat: np.ndarray, frame: GridFrame,
                  rules: KernelRules):
    """Second pass, over the usable returns only: height above the local
    ground -> class, endpoints in cell units.

    Returns:
        tuple: ``keep`` int32 (C,) indices of the cast returns, ``u``, ``v``
        float64 (C,) their endpoints in cell units, ``codes`` int8 (C,)
        RETURN_GROUND / RETURN_OBSTACLE.
    """
    m = idx.shape[0]
    keep = np.empty(m, dtype=np.int32)
    u = np.empty(m)
    v = np.empty(m)
    codes = np.empty(m, dtype=np.int8)
    c = 0
    for j in range(m):
        g = ground_flat[gk[j]]
        if g == math.inf:
            # Ground never seen (no usable return on the ground grid): the
            # height is unknown, so the return is no evidence, no ray.
            continue
        i = idx[j]
        height = float(points[i, 2]) - g
        if height > rules.max_height:
            continue
        keep[c] = i
        codes[c] = (
            RETURN_OBSTACLE
            if height > rules.obstacle_height else RETURN_GROUND)
        u[c] = ((float(points[i, 0]) - frame.x_min) /
                (frame.x_max - frame.x_min) * frame.w)
        v[c] = ((float(points[i, 1]) - frame.y_min) /
                (frame.y_max - frame.y_min) * frame.h)
        c += 1
    return keep[:c], u[:c], v[:c], codes[:c]


@njit(cache=True, nogil=True)
def _classify_compact(points: np.ndarray, frame: GridFrame,
                      sensor_xy: Tuple[float, float], rules: KernelRules):
    """The cast returns only: their indices, endpoints in cell units and
    classes (GROUND / OBSTACLE), in input order, and the ground grid.

    No array of the input's length is written but the usable list (the
    passes and their temporaries are most of the classification time).
    """
    idx, gk, lowest = _usable_returns(points, frame, sensor_xy, rules)
    ground = slope_limited_envelope(
        lowest.reshape(rules.ground_rows, rules.ground_cols),
        rules.ground_cell, rules.ground_max_slope)
    keep, u, v, codes = _cast_returns(points, idx, gk, ground.ravel(), frame,
                                      rules)
    return keep, u, v, codes, ground


@njit(cache=True, nogil=True)
def _classify(points: np.ndarray, frame: GridFrame,
              sensor_xy: Tuple[float, float], rules: KernelRules):
    """:func:`_classify_compact` scattered back to one entry per return."""
    keep, uc, vc, cc, ground = _classify_compact(points, frame, sensor_xy,
                                                 rules)
    n = points.shape[0]
    codes = np.zeros(n, dtype=np.int8)  # RETURN_SKIP
    u = np.zeros(n)
    v = np.zeros(n)
    for j in range(keep.shape[0]):
        codes[keep[j]] = cc[j]
        u[keep[j]] = uc[j]
        v[keep[j]] = vc[j]
    return u, v, codes, ground


@njit(cache=True, nogil=True)
def _evidence_fused(points: np.ndarray, frame: GridFrame,
                    sensor_xy: Tuple[float, float], origin_uv: Tuple[float,
                                                                     float],
                    rules: KernelRules) -> np.ndarray:
    """:func:`_classify_compact` then :func:`~.ray_traversal.trace_rays` of
    the cast rays in one call (the same rays and expressions as
    ``classify_returns`` + ``trace_evidence``, so the same map bit for bit).
    Classifying every return first and tracing after in a tight loop is
    faster than tracing each return as it is classified."""
    _, u, v, codes, _ = _classify_compact(points, frame, sensor_xy, rules)
    return trace_rays(u, v, codes, origin_uv[0], origin_uv[1], frame.h,
                      frame.w)


def _kernel_inputs(
    points_xyz: ArrayLike, grid: BEVGrid, sensor_origin: Tuple[float, float],
    rules: ReturnRules
) -> Tuple[np.ndarray, GridFrame, Tuple[float, float], KernelRules]:
    """Checked, typed inputs of the numba entry points: the points, the
    grid, the sensor origin (x, y) in metres and the rules."""
    points = np.asarray(points_xyz)
    if points.size == 0:
        points = np.zeros((0, 3), dtype=np.float32)
    if points.dtype not in (np.float32, np.float64):
        points = points.astype(np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError('points_xyz must have shape (N, >=3) (x, y, z, ...), '
                         f'got {points.shape}')
    if len(sensor_origin) != 2:
        raise ValueError('sensor_origin must be (x, y), LiDAR frame, m; got '
                         f'{sensor_origin!r}')
    grows, gcols = ground_grid_shape(grid, rules.ground_cell,
                                     rules.ground_margin)
    frame = GridFrame(
        x_min=float(grid.x_min),
        y_min=float(grid.y_min),
        x_max=float(grid.x_max),
        y_max=float(grid.y_max),
        h=int(grid.h),
        w=int(grid.w))
    sensor_xy = (float(sensor_origin[0]), float(sensor_origin[1]))
    return points, frame, sensor_xy, rules.kernel_rules(grows, gcols)


def classify_returns(points_xyz: ArrayLike,
                     bev_grid: GridLike,
                     sensor_origin: Tuple[float, float] = (0.0, 0.0),
                     rules: RulesLike = None) -> Tuple[np.ndarray, ...]:
    """Valid-return test and ground/obstacle class of every LiDAR return.

    Args:
        points_xyz (array-like): (N, >=3) x, y, z, LiDAR frame, metres;
            float32 or float64 (other dtypes become float64).
        bev_grid (dict | BEVGrid): The BEV grid; its z bounds are not used
            (heights are relative to the local ground).
        sensor_origin (tuple[float, float]): Ray origin, LiDAR frame, m.
        rules (ReturnRules | dict, optional): Valid-return and ground rules
            (:class:`~projects.paver.ops.return_rules.ReturnRules`, which
            documents every default and why); None: the defaults.

    Returns:
        tuple: ``u`` (N,) float64, ``v`` (N,) float64 endpoints in cell
        units (0 for skipped returns), ``codes`` (N,) int8 return classes,
        ``ground`` (rows, cols) float64 coarse ground z (LiDAR frame, m;
        ``inf`` where unseen) on a grid of ``ground_cell`` squares starting at
        ``(x_min - ground_margin, y_min - ground_margin)``.
    """
    return _classify(*_kernel_inputs(points_xyz, BEVGrid.build(bev_grid),
                                     sensor_origin, ReturnRules.build(rules)))


def build_evidence_map(points_xyz: ArrayLike,
                       bev_grid: GridLike,
                       sensor_origin: Tuple[float, float] = (0.0, 0.0),
                       rules: RulesLike = None) -> np.ndarray:
    """LiDAR evidence map on the BEV grid.

    Equal, cell for cell, to ``trace_evidence(*classify_returns(...)[:3],
    origin_uv, bev_grid.bev_hw)`` (tested), computed in one numba call.

    Args:
        points_xyz (array-like): (N, >=3) returns x, y, z, LiDAR frame, m.
            Empty input gives an all-UNKNOWN map.
        bev_grid (dict | BEVGrid): The BEV grid (rows y, columns x).
        sensor_origin (tuple[float, float]): Ray origin, LiDAR frame, m.
        rules (ReturnRules | dict, optional): Valid-return and ground rules;
            None: the defaults of
            :class:`~projects.paver.ops.return_rules.ReturnRules`.

    Returns:
        np.ndarray: uint8 (H, W) with :data:`UNKNOWN` / :data:`FREE` /
        :data:`OCCUPIED`.
    """
    grid = BEVGrid.build(bev_grid)
    points, frame, sensor_xy, kernel_rules = _kernel_inputs(
        points_xyz, grid, sensor_origin, ReturnRules.build(rules))
    (u0, ), (v0, ) = grid.to_cell_units(
        np.array([sensor_origin[0]]), np.array([sensor_origin[1]]))
    return _evidence_fused(points, frame, sensor_xy, (float(u0), float(v0)),
                           kernel_rules)
