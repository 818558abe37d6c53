"""LiDAR evidence map: exact 2D ray traversal on the BEV grid (numba).

Grid (docs/method.md section 1, ``projects.paver.structures.BEVGrid``): LiDAR
frame, +x right, +y forward; array ``(H, W)``, rows index y, columns index x;
cell ``(row, col)`` covers the half-open box
``[x_min + col * dx, x_min + (col + 1) * dx) x [y_min + row * dy, ...)`` with
``dx = (x_max - x_min) / W``, ``dy = (y_max - y_min) / H``.

Everything below the wrapper works in *cell units*, ``u = (x - x_min) /
(x_max - x_min) * W`` and ``v = (y - y_min) / (y_max - y_min) * H``
(:meth:`BEVGrid.to_cell_units`, the kernels use the same expression), where
cells are unit squares, so non-square metric cells need no special case. (The
division before the multiplication keeps the nuScenes sensor origin exactly on
the cell corner ``(50, 50)`` / ``(100, 100)``.)

Traversal rule (Amanatides & Woo 1987, made exact and tie-safe): a ray from
the sensor ``O`` to a return ``P`` *crosses* a cell when the segment spends a
positive length in it. The traversal starts in the cell of ``O + eps (P - O)``,
computes the parameter ``t`` of each next grid line directly from its index,
``(k - u0) * (1 / du)`` (no accumulated ``t_delta`` rounding), and, when an x
line and a y line are met at the same ``t`` (a corner), steps diagonally, so
the two side cells touched only at the corner are not crossed. It stops at
``t >= 1`` or where the ray leaves the grid box. The endpoint cell is the cell
that contains ``P`` (``floor``), which differs from the last crossed cell when
``P`` lies exactly on a grid line approached from below. The sensor may lie
outside the grid (cells before the ray enters are stepped over, unmarked).

Marking: all cells start UNKNOWN; every valid ray frees the cells it crosses
inside the grid (rays leaving the grid included); a ground return also frees
its endpoint cell; then obstacle endpoints inside the grid become OCCUPIED,
overriding FREE. An endpoint outside the grid marks nothing occupied.
"""
import math
from typing import Sequence, Tuple, Union

import numpy as np
from numba import njit

from projects.paver.structures.bev_grid import BEVGrid, GridLike
from projects.paver.structures.conventions import FREE, OCCUPIED, UNKNOWN
from .ground_estimate import ground_grid_shape, slope_limited_envelope
from .return_rules import ReturnRules, RulesLike

__all__ = [
    'UNKNOWN', 'FREE', 'OCCUPIED', 'RETURN_SKIP', 'RETURN_GROUND',
    'RETURN_OBSTACLE', 'ReturnRules', 'trace_evidence', 'classify_returns',
    'build_evidence_map'
]

#: Per-return classes (int8) of :func:`classify_returns`.
RETURN_SKIP = 0  # not used at all (non-finite, self-return, too high)
RETURN_GROUND = 1  # frees its ray, endpoint cell included
RETURN_OBSTACLE = 2  # frees its ray, endpoint cell OCCUPIED

ArrayLike = Union[np.ndarray, Sequence[Sequence[float]]]


@njit(cache=True)
def _axis_setup(a0: float, da: float):
    """Start cell, step, next grid line and 1/da along one axis."""
    if da > 0.0:
        i = int(math.floor(a0))
        return i, 1, i + 1.0, 1.0 / da
    if da < 0.0:
        i = int(math.ceil(a0)) - 1
        return i, -1, float(i), 1.0 / da
    # No motion on this axis: its next line is never met. A line "at a0 + 1"
    # times 1/0 = inf gives t = inf through the same expression as the others.
    return int(math.floor(a0)), 0, a0 + 1.0, math.inf


@njit(cache=True)
def _trace_ray(grid: np.ndarray, u0: float, v0: float, u1: float,
               v1: float) -> None:
    """Set FREE every in-grid cell the open segment (u0,v0)->(u1,v1) crosses.

    The crossing parameter of grid line ``k`` is ``(k - u0) * (1 / du)``
    (the tests' reference uses the same expression, so ties agree bit for
    bit); it is recomputed from the line index at every step rather than
    accumulated, so rounding never drifts along a long ray.
    """
    h, w = grid.shape
    du = u1 - u0
    dv = v1 - v0
    if du == 0.0 and dv == 0.0:
        return  # zero length: crosses nothing
    ix, sx, bx, idu = _axis_setup(u0, du)
    iy, sy, by, idv = _axis_setup(v0, dv)
    tx = (bx - u0) * idu
    ty = (by - v0) * idv
    # Last t worth visiting: the segment end or where the ray leaves the
    # grid box (later cells are outside), whichever comes first.
    t_end = 1.0
    if sx > 0:
        t_end = min(t_end, (w - u0) * idu)
    elif sx < 0:
        t_end = min(t_end, (0.0 - u0) * idu)
    if sy > 0:
        t_end = min(t_end, (h - v0) * idv)
    elif sy < 0:
        t_end = min(t_end, (0.0 - v0) * idv)
    # Branchy on purpose: measured 2.5x faster than a branch-free update.
    while True:
        if 0 <= ix < w and 0 <= iy < h:
            grid[iy, ix] = FREE
        if tx < ty:
            if tx >= t_end:
                break
            ix += sx
            bx += sx
            tx = (bx - u0) * idu
        elif ty < tx:
            if ty >= t_end:
                break
            iy += sy
            by += sy
            ty = (by - v0) * idv
        else:  # corner: both lines at the same t, step diagonally
            if tx >= t_end:
                break
            ix += sx
            bx += sx
            tx = (bx - u0) * idu
            iy += sy
            by += sy
            ty = (by - v0) * idv


@njit(cache=True)
def _trace_all(u: np.ndarray, v: np.ndarray, codes: np.ndarray, u0: float,
               v0: float, h: int, w: int) -> np.ndarray:
    grid = np.zeros((h, w), dtype=np.uint8)  # UNKNOWN
    n = u.shape[0]
    for i in range(n):
        if codes[i] != RETURN_SKIP:
            _trace_ray(grid, u0, v0, u[i], v[i])
    for i in range(n):
        if codes[i] == RETURN_GROUND:
            # Float tests first: int() of a huge coordinate is undefined.
            if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
                grid[int(math.floor(v[i])), int(math.floor(u[i]))] = FREE
    for i in range(n):
        if codes[i] == RETURN_OBSTACLE:
            if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
                grid[int(math.floor(v[i])), int(math.floor(u[i]))] = OCCUPIED
    return grid


def trace_evidence(u: np.ndarray, v: np.ndarray, codes: np.ndarray,
                   origin_uv: Tuple[float, float],
                   bev_hw: Sequence[int]) -> np.ndarray:
    """Evidence map from endpoints already in cell units (the exact kernel).

    Args:
        u, v (np.ndarray): Endpoints in cell units (see module docstring),
            shape (N,), finite.
        codes (np.ndarray): int8 (N,) :data:`RETURN_SKIP` /
            :data:`RETURN_GROUND` / :data:`RETURN_OBSTACLE`.
        origin_uv (tuple[float, float]): Sensor position in cell units.
        bev_hw (Sequence[int]): Grid ``(H, W)``.

    Returns:
        np.ndarray: uint8 (H, W) of UNKNOWN / FREE / OCCUPIED.
    """
    hw = tuple(int(n) for n in bev_hw)
    if len(hw) != 2 or min(hw) <= 0:
        raise ValueError('trace_evidence: bev_hw must be (H, W) with H, W > '
                         f'0, got {tuple(bev_hw)!r}')
    h, w = hw
    u = np.ascontiguousarray(u, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    codes = np.ascontiguousarray(codes, dtype=np.int8)
    if not (u.ndim == 1 and u.shape == v.shape == codes.shape):
        raise ValueError('u, v and codes must share one shape (N,), got '
                         f'{u.shape}, {v.shape}, {codes.shape}')
    return _trace_all(u, v, codes, float(origin_uv[0]), float(origin_uv[1]), h,
                      w)


@njit(cache=True)
def _classify(points: np.ndarray, x_min: float, y_min: float, x_max: float,
              y_max: float, h: int, w: int, ox: float, oy: float,
              min_range: float, box: Tuple[float, float, float, float],
              obstacle_height: float, max_height: float, gcell: float,
              gmargin: float, grows: int, gcols: int, max_slope: float):
    n = points.shape[0]
    gx_min = x_min - gmargin
    gy_min = y_min - gmargin
    inv_gcell = 1.0 / gcell
    min_r2 = min_range * min_range
    # Pass 1: valid-return test; lowest z per ground cell. ``gk`` keeps the
    # flat ground cell of a usable return (-1: not usable). Returns beyond
    # the ground grid read its nearest border cell but do not shape it: they
    # cannot be OCCUPIED, their ground only decides whether the ray is cast.
    gk = np.empty(n, dtype=np.int32)
    lowest = np.full(grows * gcols, np.inf)
    for i in range(n):
        gk[i] = -1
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
        gk[i] = k
        if on_grid:
            lowest[k] = min(lowest[k], z)  # branch-free: measured faster
    ground = slope_limited_envelope(
        lowest.reshape(grows, gcols), gcell, max_slope)
    ground_flat = ground.ravel()
    # Pass 2: height above the local ground -> class; cell units.
    codes = np.zeros(n, dtype=np.int8)
    u = np.zeros(n)
    v = np.zeros(n)
    for i in range(n):
        k = gk[i]
        if k < 0:
            continue
        height = float(points[i, 2]) - ground_flat[k]  # -inf: ground unseen
        if height > max_height:
            continue
        codes[
            i] = RETURN_OBSTACLE if height > obstacle_height else RETURN_GROUND
        u[i] = (float(points[i, 0]) - x_min) / (x_max - x_min) * w
        v[i] = (float(points[i, 1]) - y_min) / (y_max - y_min) * h
    return u, v, codes, ground


@njit(cache=True)
def _evidence_fused(points: np.ndarray, x_min: float, y_min: float,
                    x_max: float, y_max: float, h: int, w: int, ox: float,
                    oy: float, u0: float, v0: float, min_range: float,
                    box: Tuple[float, float, float,
                               float], obstacle_height: float,
                    max_height: float, gcell: float, gmargin: float,
                    grows: int, gcols: int, max_slope: float) -> np.ndarray:
    """``_classify`` then ``_trace_all`` in one call (same helpers, same
    expressions, so the same map bit for bit). Classifying every return
    first and tracing after in a tight loop measured faster than tracing
    each return as it is classified."""
    u, v, codes, _ = _classify(points, x_min, y_min, x_max, y_max, h, w, ox,
                               oy, min_range, box, obstacle_height, max_height,
                               gcell, gmargin, grows, gcols, max_slope)
    return _trace_all(u, v, codes, u0, v0, h, w)


def _kernel_args(points_xyz: ArrayLike, grid: BEVGrid,
                 sensor_origin: Tuple[float,
                                      float], rules: ReturnRules) -> tuple:
    """Checked, typed arguments shared by the two numba entry points, in
    the kernels' order: points, the grid (x_min, y_min, x_max, y_max, H, W),
    the sensor origin, then ``rules.kernel_args``."""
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
    return (points, grid.x_min, grid.y_min, grid.x_max,
            grid.y_max, grid.h, grid.w, float(sensor_origin[0]),
            float(sensor_origin[1]), *rules.kernel_args(grows, gcols))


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
    return _classify(*_kernel_args(points_xyz, BEVGrid.build(bev_grid),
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
    args = _kernel_args(points_xyz, grid, sensor_origin,
                        ReturnRules.build(rules))
    (u0, ), (v0, ) = grid.to_cell_units(
        np.array([sensor_origin[0]]), np.array([sensor_origin[1]]))
    return _evidence_fused(*args[:9], float(u0), float(v0), *args[9:])
