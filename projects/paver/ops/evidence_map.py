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

Traversal rule (Amanatides & Woo 1987, made exact): a ray from the sensor
``O`` to a return ``P`` *crosses* a cell when the segment spends a positive
length in it (cells half-open). So:

- through a lattice point (an x line and a y line met at the same ``t``) the
  ray passes diagonally and frees neither side cell, which it only touches;
- a ray ending exactly on a grid line does not enter the cell beyond it (the
  line through the end point is not crossed); the endpoint cell is the cell
  that contains ``P`` (``floor``), which is that next cell when ``P`` is
  approached from below;
- a ray along a grid line lies in the cells on its upper side (half-open);
- the sensor may lie outside the grid (cells before the ray enters are
  stepped over, unmarked); a ray stops where it leaves the grid.

"Exact" means exact for the float64 endpoints as given: the crossed cells
are those of the real segment between the two stored cell-unit points, with
no rounding anywhere in the decision (the rational reference in
tests/test_ops/exact_traversal.py agrees on every ray of a 20,800-ray tie
stress set; sub-ulp near misses: none differ). The next x and y lines are
ordered by their float parameters where that order is certain, and by an
exact sign of ``(k - u0) * (v1 - v0) - (j - v0) * (u1 - u0)`` (float
expansions, :func:`_exact_cross_sign`) within a margin of a tie; where a
line falls relative to the end point and to the grid border is an integer
fact. Exact for cell-unit coordinates below ``2**500`` in magnitude (no
overflow in the exact products); the metres -> cell-units conversion before
it (:meth:`BEVGrid.to_cell_units`) rounds as it always did, so a tie in
metres is a tie here only where that conversion is exact (the nuScenes
sensor origin is: ``(50, 50)`` / ``(100, 100)``).

Speed: most cells near the sensor are crossed by thousands of rays. After
tracing every 16th, then every 4th ray, every in-grid cell closer to the
sensor than the nearest non-FREE cell is FREE, so the remaining rays skip
their part inside that disk (:func:`_trace_all`): the same map as tracing
each ray in full (:func:`_trace_all_plain`, tested), in about 0.7 of its
time on the real sweep at 100 x 100, classification included.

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
RETURN_SKIP = 0  # no ray: non-finite, self-return, too high, ground unseen
RETURN_GROUND = 1  # frees its ray, endpoint cell included
RETURN_OBSTACLE = 2  # frees its ray, endpoint cell OCCUPIED

ArrayLike = Union[np.ndarray, Sequence[Sequence[float]]]

# Exact predicate: the one place a near tie is decided.
_SPLITTER = 134217729.0  # 2**27 + 1: Dekker's split of a float64
# Two float crossing parameters within this factor of each other may be
# misordered by rounding (each carries at most 4 roundings, relative error
# <= 4 * 2**-53 = 4.4e-16); such pairs are ordered by the exact predicate.
# 2e-14 is ~20x that bound, so the float order is only trusted where it is
# certain.
_NEAR = 1.0 + 2.0e-14
# The stages of ``_trace_all``: every 16th ray, then every 4th, then all.
# On the real sweep the FREE disk after them has radius 11 and 25 cells at
# 100 x 100 (25: that of all rays); measured faster than one seed stage of
# every 4th, 8th or 16th ray.
_SEED_STRIDES = (16, 4)


@njit(cache=True, nogil=True)
def _two_sum(a: float, b: float):
    """``a + b`` as ``(s, e)`` with ``s + e`` exact (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, nogil=True)
def _two_prod(a: float, b: float):
    """``a * b`` as ``(p, e)`` with ``p + e`` exact (Dekker; no FMA needed,
    exact for ``|a|, |b| < 2**996``)."""
    p = a * b
    c = _SPLITTER * a
    ahi = c - (c - a)
    alo = a - ahi
    c = _SPLITTER * b
    bhi = c - (c - b)
    blo = b - bhi
    return p, alo * blo - (((p - ahi * bhi) - alo * bhi) - ahi * blo)


@njit(cache=True, nogil=True)
def _exact_cross_sign(a0: float, b0: float, a1: float, b1: float, ka: float,
                      kb: float) -> int:
    """Sign of ``(ka - a0) * (b1 - b0) - (kb - b0) * (a1 - a0)``, exactly.

    The four differences are split into exact two-float sums, the eight
    products of their parts into exact two-float products, and the sixteen
    terms summed into a non-overlapping expansion (Shewchuk 1997,
    Grow-Expansion), whose most significant non-zero part has the sign of
    the exact sum. Only reached for near ties, so its cost does not matter.
    """
    ah, al = _two_sum(ka, -a0)
    bh, bl = _two_sum(b1, -b0)
    ch, cl = _two_sum(kb, -b0)
    dh, dl = _two_sum(a1, -a0)
    factors = ((ah, bh, 1.0), (ah, bl, 1.0), (al, bh, 1.0), (al, bl, 1.0),
               (ch, dh, -1.0), (ch, dl, -1.0), (cl, dh, -1.0), (cl, dl, -1.0))
    expansion = np.zeros(16)
    m = 0
    for x, y, sign in factors:
        p, e = _two_prod(x, y)
        for q in (e * sign, p * sign):
            for i in range(m):
                q, expansion[i] = _two_sum(q, expansion[i])
            expansion[m] = q
            m += 1
    for i in range(m - 1, -1, -1):
        if expansion[i] != 0.0:
            return 1 if expansion[i] > 0.0 else -1
    return 0


@njit(cache=True, nogil=True)
def _axis_start(a0: float, a1: float, n: int):
    """Start cell, step, first grid line and stop line along one axis of the
    segment a0 -> a1 on a grid of ``n`` cells.

    The stop line is the first line *not* to cross: the first one at or
    past the end point (a line through the end point is not crossed, the
    ray does not enter the next cell) or the grid's far border (crossing it
    leaves the grid), whichever comes first. Both are exact float integers.
    """
    if a1 > a0:
        i = int(math.floor(a0))
        return i, 1, i + 1.0, min(math.ceil(a1), float(n))
    if a1 < a0:
        # Leaving a0 downwards: a0 on a line k starts in cell k - 1.
        i = int(math.ceil(a0)) - 1
        return i, -1, float(i), max(math.floor(a1), 0.0)
    return int(math.floor(a0)), 0, math.inf, math.inf


@njit(cache=True, nogil=True)
def _cell_after_line(a0: float, b0: float, a1: float, b1: float, k: float,
                     sa: int, sb: int) -> int:
    """Cell index along ``b`` of the segment just after it crosses the
    ``a`` line ``k`` (``k`` strictly between ``a0`` and ``a1``), exactly.

    The float crossing ``b0 + (k - a0) * (db / da)`` decides unless it lies
    within ``1e-9`` (relative) of an integer ``j`` (its error is a few ulps);
    then the exact sign of ``(k - a0) * db - (j - b0) * da`` says on which
    side of ``j`` the crossing lies, and on it (through the lattice point)
    the ray goes on diagonally.
    """
    if sb == 0:
        return int(math.floor(b0))
    bf = b0 + (k - a0) * ((b1 - b0) / (a1 - a0))
    j = math.floor(bf + 0.5)
    if abs(bf - j) > 1e-9 * (1.0 + abs(b0) + abs(bf)):
        return int(math.floor(bf))
    side = _exact_cross_sign(a0, b0, a1, b1, k, j) * sa  # sign(b - j)
    if side > 0 or (side == 0 and sb > 0):
        return int(j)
    return int(j) - 1


@njit(cache=True, nogil=True)
def _trace_segment(grid: np.ndarray, u0: float, v0: float, u1: float,
                   v1: float, t_skip: float, t_stop: float) -> None:
    """Set FREE every in-grid cell the segment (u0,v0)->(u1,v1) crosses.

    Exact for float64 endpoints (module docstring). The next x and y lines
    are ordered by their float parameters ``(k - u0) * (1 / du)`` only
    where that order is certain (they differ by more than the factor
    ``_NEAR``); a near tie is decided by :func:`_exact_cross_sign`, and an
    exact tie (the segment passes through the lattice point) steps
    diagonally. The traversal ends before the first stop line
    (:func:`_axis_start`); on the fast path that test is ``t >= t_end``
    against the stop line's parameter, which is exact because the float
    parameter of a line grows strictly with its index and the certain order
    puts the other axis' stop line later.

    ``t_skip > 0`` starts the traversal late: just after the last line of
    the major axis at or before the point at ``t_skip`` (its row or column
    found exactly by :func:`_cell_after_line`); the caller knows every cell
    before that point FREE, with a margin far above the float error of the
    jump. 0: from the start.

    ``t_stop`` cuts the traversal early: no line at a float parameter
    ``>= t_stop`` is crossed (inf: to the end). Again the caller knows the
    cells beyond it FREE, with a margin.
    """
    h, w = grid.shape
    ix, sx, bx, kx = _axis_start(u0, u1, w)
    iy, sy, by, ky = _axis_start(v0, v1, h)
    if sx == 0 and sy == 0:
        return  # zero length: crosses nothing
    # Outside on one axis and not moving towards the grid: never enters.
    if ((ix >= w and sx >= 0) or (ix < 0 and sx <= 0) or (iy >= h and sy >= 0)
            or (iy < 0 and sy <= 0)):
        return
    idu = 1.0 / (u1 - u0) if sx != 0 else 0.0
    idv = 1.0 / (v1 - v0) if sy != 0 else 0.0
    tx = (bx - u0) * idu if sx != 0 else math.inf
    ty = (by - v0) * idv if sy != 0 else math.inf
    if t_skip > 0.0:
        if abs(u1 - u0) >= abs(v1 - v0):  # jump to an x line
            k = math.floor(u0 + t_skip * (u1 - u0))
            if sx < 0:
                k = math.ceil(u0 + t_skip * (u1 - u0))
            if (k - bx) * sx >= 0.0:  # at or past the first line
                if (kx - k) * sx <= 0.0:
                    return  # every in-grid cell lies before the skip point
                ix = int(k) if sx > 0 else int(k) - 1
                bx = k + sx
                tx = (bx - u0) * idu
                iy = _cell_after_line(u0, v0, u1, v1, k, sx, sy)
                if (sy > 0 and iy >= h) or (sy < 0 and iy < 0):
                    return  # left the grid before the skip point
                if sy != 0:
                    by = iy + 1.0 if sy > 0 else float(iy)
                    ty = (by - v0) * idv
        else:  # the same along y
            k = math.floor(v0 + t_skip * (v1 - v0))
            if sy < 0:
                k = math.ceil(v0 + t_skip * (v1 - v0))
            if (k - by) * sy >= 0.0:
                if (ky - k) * sy <= 0.0:
                    return
                iy = int(k) if sy > 0 else int(k) - 1
                by = k + sy
                ty = (by - v0) * idv
                ix = _cell_after_line(v0, u0, v1, u1, k, sy, sx)
                if (sx > 0 and ix >= w) or (sx < 0 and ix < 0):
                    return
                if sx != 0:
                    bx = ix + 1.0 if sx > 0 else float(ix)
                    tx = (bx - u0) * idu
    t_end = t_stop
    if sx != 0:
        t_end = min(t_end, (kx - u0) * idu)
    if sy != 0:
        t_end = min(t_end, (ky - v0) * idv)
    # Branchy on purpose (the certain order steps at once; measured faster
    # than deciding first and stepping after, and than a branch-free
    # update). Near ties leave the fast branches for the exact predicate.
    while True:
        if 0 <= ix < w and 0 <= iy < h:
            grid[iy, ix] = FREE
        if ty > tx * _NEAR:  # the x line comes first, certainly
            if tx >= t_end:
                return
            ix += sx
            bx += sx
            tx = (bx - u0) * idu
        elif tx > ty * _NEAR:  # the y line
            if ty >= t_end:
                return
            iy += sy
            by += sy
            ty = (by - v0) * idv
        else:  # near or exact tie: stop lines tested exactly
            order = _exact_cross_sign(u0, v0, u1, v1, bx, by) * sx * sy
            if order < 0:
                if bx == kx or tx >= t_stop:
                    return
                ix += sx
                bx += sx
                tx = (bx - u0) * idu
            elif order > 0:
                if by == ky or ty >= t_stop:
                    return
                iy += sy
                by += sy
                ty = (by - v0) * idv
            else:  # through the lattice point: diagonal
                if bx == kx or by == ky or tx >= t_stop:
                    return
                ix += sx
                bx += sx
                tx = (bx - u0) * idu
                iy += sy
                by += sy
                ty = (by - v0) * idv


@njit(cache=True, nogil=True)
def _free_radius(grid: np.ndarray, u0: float, v0: float) -> float:
    """Distance, in cell units, from (u0, v0) to the nearest in-grid cell
    that is not FREE (inf: every cell is FREE). Every in-grid cell that
    comes closer to (u0, v0) than this is FREE."""
    h, w = grid.shape
    best = math.inf  # squared distance
    for r in range(h):
        dy = max(0.0, r - v0, v0 - (r + 1.0))
        if dy * dy >= best:
            continue
        for c in range(w):
            if grid[r, c] != FREE:
                dx = max(0.0, c - u0, u0 - (c + 1.0))
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
    return math.sqrt(best)


@njit(cache=True, nogil=True)
def _mark_endpoints(grid: np.ndarray, u: np.ndarray, v: np.ndarray,
                    codes: np.ndarray) -> None:
    h, w = grid.shape
    n = u.shape[0]
    for i in range(n):
        if codes[i] == RETURN_GROUND:
            # Float tests first: int() of a huge coordinate is undefined.
            if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
                grid[int(math.floor(v[i])), int(math.floor(u[i]))] = FREE
    for i in range(n):
        if codes[i] == RETURN_OBSTACLE:
            if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
                grid[int(math.floor(v[i])), int(math.floor(u[i]))] = OCCUPIED


@njit(cache=True, nogil=True)
def _trace_all_plain(u: np.ndarray, v: np.ndarray, codes: np.ndarray,
                     u0: float, v0: float, h: int, w: int) -> np.ndarray:
    """The plain traversal: every ray in full from the sensor, then the
    endpoint marks. Same map as :func:`_trace_all` (tested); the
    benchmark's baseline."""
    grid = np.zeros((h, w), dtype=np.uint8)  # UNKNOWN
    for i in range(u.shape[0]):
        if codes[i] != RETURN_SKIP:
            _trace_segment(grid, u0, v0, u[i], v[i], 0.0, math.inf)
    _mark_endpoints(grid, u, v, codes)
    return grid


@njit(cache=True, nogil=True)
def _trace_rest(grid: np.ndarray, u: np.ndarray, v: np.ndarray,
                codes: np.ndarray, u0: float, v0: float, stride: int,
                done: int, r: float) -> None:
    """Trace the rays ``i % stride == 0`` but not ``i % done == 0`` (all
    rays but those for ``stride = 1``; ``done = 0``: none done yet),
    skipping each ray's part inside the FREE disk of radius ``r`` around
    the sensor (see :func:`_trace_all`)."""
    h, w = grid.shape
    for i in range(0, u.shape[0], stride):
        if codes[i] == RETURN_SKIP or (done > 0 and i % done == 0):
            continue
        if r <= 0.0:
            _trace_segment(grid, u0, v0, u[i], v[i], 0.0, math.inf)
            continue
        du = u[i] - u0
        dv = v[i] - v0
        length = math.sqrt(du * du + dv * dv)
        if length <= r:
            continue  # the whole ray lies in the FREE disk
        if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
            _trace_segment(grid, u[i], v[i], u0, v0, 0.0, 1.0 - r / length)
        else:
            _trace_segment(grid, u0, v0, u[i], v[i], r / length, math.inf)


@njit(cache=True, nogil=True)
def _trace_all(u: np.ndarray, v: np.ndarray, codes: np.ndarray, u0: float,
               v0: float, h: int, w: int) -> np.ndarray:
    """Every ray's crossed cells, then the endpoint marks (module docstring),
    skipping the part of each ray that lies in a disk already all FREE.

    In stages (``_SEED_STRIDES``): every 16th ray in full, then every 4th,
    then the rest. After each stage every in-grid cell closer to the sensor
    than ``r`` (:func:`_free_radius`) is FREE, so the next stage skips each
    ray's part inside that disk: a ray shorter than ``r`` entirely; a ray
    ending in the grid is traced from its endpoint back and stops where it
    enters the disk (a ray crosses the same cells in either direction: the
    crossing rule is symmetric); a ray ending outside is traced from where
    it leaves the disk (:func:`_trace_segment` finds that cell exactly) to
    where it leaves the grid. The skipped cells are FREE already, so the map
    equals the plain traversal's cell for cell (tested).
    """
    grid = np.zeros((h, w), dtype=np.uint8)  # UNKNOWN
    r = 0.0
    done = 0
    for stride in _SEED_STRIDES:
        _trace_rest(grid, u, v, codes, u0, v0, stride, done, r)
        done = stride
        # Margins far above the float error of the cuts (~1e-13 cells).
        r = _free_radius(grid, u0, v0) * (1.0 - 1e-9) - 1e-6
    _trace_rest(grid, u, v, codes, u0, v0, 1, done, r)
    _mark_endpoints(grid, u, v, codes)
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


@njit(cache=True, nogil=True)
def _classify_compact(points: np.ndarray, x_min: float, y_min: float,
                      x_max: float, y_max: float, h: int, w: int, ox: float,
                      oy: float, min_range: float, box: Tuple[float, float,
                                                              float, float],
                      obstacle_height: float, max_height: float, gcell: float,
                      gmargin: float, grows: int, gcols: int,
                      max_slope: float):
    """The cast returns only: their indices, endpoints in cell units and
    classes (GROUND / OBSTACLE), in input order, and the ground grid.

    One pass over the points finds the usable returns (finite, beyond
    ``min_range``, outside the self box) and the lowest z per ground cell;
    the second pass runs over the usable returns only. No array of the
    input's length is written but the usable list (measured: the passes
    and their temporaries were most of the classification time).
    """
    n = points.shape[0]
    gx_min = x_min - gmargin
    gy_min = y_min - gmargin
    inv_gcell = 1.0 / gcell
    min_r2 = min_range * min_range
    # Usable returns and their flat ground cell. Returns beyond the ground
    # grid read its nearest border cell but do not shape it: they cannot be
    # OCCUPIED, their ground only decides whether the ray is cast.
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
            lowest[k] = min(lowest[k], z)  # branch-free: measured faster
    ground = slope_limited_envelope(
        lowest.reshape(grows, gcols), gcell, max_slope)
    ground_flat = ground.ravel()
    # Height above the local ground -> class; cell units.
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
        if height > max_height:
            continue
        keep[c] = i
        codes[c] = (
            RETURN_OBSTACLE if height > obstacle_height else RETURN_GROUND)
        u[c] = (float(points[i, 0]) - x_min) / (x_max - x_min) * w
        v[c] = (float(points[i, 1]) - y_min) / (y_max - y_min) * h
        c += 1
    return keep[:c], u[:c], v[:c], codes[:c], ground


@njit(cache=True, nogil=True)
def _classify(points: np.ndarray, x_min: float, y_min: float, x_max: float,
              y_max: float, h: int, w: int, ox: float, oy: float,
              min_range: float, box: Tuple[float, float, float, float],
              obstacle_height: float, max_height: float, gcell: float,
              gmargin: float, grows: int, gcols: int, max_slope: float):
    """:func:`_classify_compact` scattered back to one entry per return."""
    keep, uc, vc, cc, ground = _classify_compact(
        points, x_min, y_min, x_max, y_max, h, w, ox, oy, min_range, box,
        obstacle_height, max_height, gcell, gmargin, grows, gcols, max_slope)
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
def _evidence_fused(points: np.ndarray, x_min: float, y_min: float,
                    x_max: float, y_max: float, h: int, w: int, ox: float,
                    oy: float, u0: float, v0: float, min_range: float,
                    box: Tuple[float, float, float,
                               float], obstacle_height: float,
                    max_height: float, gcell: float, gmargin: float,
                    grows: int, gcols: int, max_slope: float) -> np.ndarray:
    """:func:`_classify_compact` then :func:`_trace_all` of the cast rays
    in one call (the same rays and expressions as ``classify_returns`` +
    ``trace_evidence``, so the same map bit for bit). Classifying every
    return first and tracing after in a tight loop measured faster than
    tracing each return as it is classified."""
    _, u, v, codes, _ = _classify_compact(points, x_min, y_min, x_max, y_max,
                                          h, w, ox, oy, min_range, box,
                                          obstacle_height, max_height, gcell,
                                          gmargin, grows, gcols, max_slope)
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
