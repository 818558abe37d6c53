"""Exact 2D ray traversal of the evidence map on the BEV grid (numba).

Everything here works in *cell units* (:meth:`BEVGrid.to_cell_units`):
``u = (x - x_min) / (x_max - x_min) * W``, ``v = (y - y_min) / (y_max -
y_min) * H``, so cells are unit squares, cell ``(row, col)`` the half-open
square ``[col, col + 1) x [row, row + 1)``, and non-square metric cells need
no special case.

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
no rounding anywhere in the decision (tested against the rational reference
of tests/test_ops/exact_traversal.py). The next x and y lines are ordered by
their float parameters where that order is certain, and by an exact sign of
``(k - u0) * (v1 - v0) - (j - v0) * (u1 - u0)`` (float expansions,
:func:`_exact_cross_sign`) within a margin of a tie; where a line falls
relative to the end point and to the grid border is an integer fact. Exact
for cell-unit coordinates below ``2**500`` in magnitude (no overflow in the
exact products). A tie in metres is a tie here only where the metres ->
cell-units conversion is exact (the nuScenes sensor origin is: ``(50, 50)``
/ ``(100, 100)``).

Speed: most cells near the sensor are crossed by thousands of rays. After
tracing every 16th, then every 4th ray, every in-grid cell closer to the
sensor than the nearest non-FREE cell is FREE, so the remaining rays skip
their part inside that disk (:func:`trace_rays`): the same map as tracing
each ray in full with :func:`trace_segment` (tested; the benchmark times
both).

Marking: all cells start UNKNOWN; every cast ray frees the cells it crosses
inside the grid (rays leaving the grid included); a ground return also frees
its endpoint cell; then obstacle endpoints inside the grid become OCCUPIED,
overriding FREE. An endpoint outside the grid marks nothing occupied.
"""
import math
from typing import Sequence, Tuple

import numpy as np
from numba import njit

from projects.paver.structures.conventions import FREE, OCCUPIED

__all__ = [
    'RETURN_SKIP', 'RETURN_GROUND', 'RETURN_OBSTACLE', 'trace_segment',
    'mark_endpoints', 'trace_rays', 'trace_evidence'
]

#: Per-return classes (int8), the input of the traversal.
RETURN_SKIP = 0  # no ray: non-finite, self-return, too high, ground unseen
RETURN_GROUND = 1  # frees its ray, endpoint cell included
RETURN_OBSTACLE = 2  # frees its ray, endpoint cell OCCUPIED

_SPLITTER = 134217729.0  # 2**27 + 1: Dekker's split of a float64
# Two float crossing parameters within this factor of each other may be
# misordered by rounding (each carries at most 4 roundings, relative error
# <= 4 * 2**-53 = 4.4e-16); such pairs are ordered by the exact predicate.
# 2e-14 is ~20x that bound, so the float order is only trusted where it is
# certain.
_NEAR = 1.0 + 2.0e-14
# The stages of ``trace_rays``: every 16th ray, then every 4th, then all.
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
    """Traversal state along one axis of the segment a0 -> a1 on a grid of
    ``n`` cells: ``(cell, step, next line, stop line)``.

    The stop line is the first line *not* to cross: the first one at or
    past the end point (a line through the end point is not crossed, the
    ray does not enter the next cell) or the grid's far border (crossing it
    leaves the grid), whichever comes first. Both lines are exact float
    integers (inf on an axis the segment does not move along).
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


@njit(cache=True, nogil=True, inline='always')
def _skip_along(a0: float, b0: float, a1: float, b1: float, t_skip: float,
                axis_a, axis_b, nb: int):
    """Advance the traversal state to the point at parameter ``t_skip``.

    ``a`` is the segment's major axis (``|a1 - a0| >= |b1 - b0|``), ``b``
    the other one, with ``nb`` cells; ``axis_a`` / ``axis_b`` are their
    :func:`_axis_start` states. The state moves to just after the last
    ``a`` line at or before the skip point, its ``b`` cell found exactly by
    :func:`_cell_after_line`; a skip point before the first line changes
    nothing.

    Returns:
        tuple: ``(inside, axis_a, axis_b)``; ``inside`` is False when no
        in-grid cell is left to cross after the skip point.
    """
    ia, sa, ba, ka = axis_a
    ib, sb, bb, kb = axis_b
    k = math.floor(a0 + t_skip * (a1 - a0))
    if sa < 0:
        k = math.ceil(a0 + t_skip * (a1 - a0))
    if (k - ba) * sa < 0.0:  # before the first line
        return True, axis_a, axis_b
    if (ka - k) * sa <= 0.0:
        return False, axis_a, axis_b  # every in-grid cell lies before it
    ia = int(k) if sa > 0 else int(k) - 1
    ba = float(k + sa)
    ib = _cell_after_line(a0, b0, a1, b1, k, sa, sb)
    if (sb > 0 and ib >= nb) or (sb < 0 and ib < 0):
        return False, axis_a, axis_b  # left the grid before the skip point
    if sb != 0:
        bb = ib + 1.0 if sb > 0 else float(ib)
    return True, (ia, sa, ba, ka), (ib, sb, bb, kb)


@njit(cache=True, nogil=True, inline='always')
def _walk(grid: np.ndarray, u0: float, v0: float, u1: float, v1: float, axis_x,
          axis_y, t_stop: float) -> None:
    """Step cell by cell from the state ``axis_x`` / ``axis_y``
    (:func:`_axis_start`), setting in-grid cells FREE, until the first stop
    line or the first line at a float parameter ``>= t_stop``.

    The next x and y lines are ordered by their float parameters ``(k -
    u0) * (1 / du)`` only where that order is certain (they differ by more
    than the factor ``_NEAR``); a near tie is decided by
    :func:`_exact_cross_sign`, and an exact tie (the segment passes through
    the lattice point) steps diagonally. On the certain path the stop test
    is ``t >= t_end`` against the stop line's parameter, which is exact
    because the float parameter of a line grows strictly with its index and
    the certain order puts the other axis' stop line later.
    """
    h, w = grid.shape
    ix, sx, bx, kx = axis_x
    iy, sy, by, ky = axis_y
    idu = 1.0 / (u1 - u0) if sx != 0 else 0.0
    idv = 1.0 / (v1 - v0) if sy != 0 else 0.0
    tx = (bx - u0) * idu if sx != 0 else math.inf
    ty = (by - v0) * idv if sy != 0 else math.inf
    t_end = t_stop
    if sx != 0:
        t_end = min(t_end, (kx - u0) * idu)
    if sy != 0:
        t_end = min(t_end, (ky - v0) * idv)
    # Branchy on purpose: the certain order steps at once, faster than
    # deciding first and stepping after, or a branch-free update.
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
def trace_segment(grid: np.ndarray, u0: float, v0: float, u1: float, v1: float,
                  t_skip: float, t_stop: float) -> None:
    """Set FREE every in-grid cell the segment (u0,v0)->(u1,v1) crosses.

    Exact for float64 endpoints (module docstring).

    Args:
        grid (np.ndarray): uint8 (H, W), written in place.
        u0, v0, u1, v1 (float): Segment ends in cell units.
        t_skip (float): > 0 starts the traversal late, just after the last
            line of the major axis at or before the point at ``t_skip``
            (:func:`_skip_along`); the caller knows every cell before that
            point FREE, with a margin far above the float error of the
            jump. 0: from the start.
        t_stop (float): No line at a float parameter ``>= t_stop`` is
            crossed (inf: to the end); the caller knows the cells beyond it
            FREE, with a margin.
    """
    h, w = grid.shape
    axis_x = _axis_start(u0, u1, w)
    axis_y = _axis_start(v0, v1, h)
    ix, sx = axis_x[0], axis_x[1]
    iy, sy = axis_y[0], axis_y[1]
    if sx == 0 and sy == 0:
        return  # zero length: crosses nothing
    # Outside on one axis and not moving towards the grid: never enters.
    if ((ix >= w and sx >= 0) or (ix < 0 and sx <= 0) or (iy >= h and sy >= 0)
            or (iy < 0 and sy <= 0)):
        return
    if t_skip > 0.0:
        if abs(u1 - u0) >= abs(v1 - v0):  # jump to an x line
            inside, axis_x, axis_y = _skip_along(u0, v0, u1, v1, t_skip,
                                                 axis_x, axis_y, h)
        else:  # the same along y
            inside, axis_y, axis_x = _skip_along(v0, u0, v1, u1, t_skip,
                                                 axis_y, axis_x, w)
        if not inside:
            return
    _walk(grid, u0, v0, u1, v1, axis_x, axis_y, t_stop)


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
def mark_endpoints(grid: np.ndarray, u: np.ndarray, v: np.ndarray,
                   codes: np.ndarray) -> None:
    """Set the in-grid endpoint cells of ground returns FREE, then those of
    obstacle returns OCCUPIED (in place; ``u``, ``v`` in cell units)."""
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
def _trace_rest(grid: np.ndarray, u: np.ndarray, v: np.ndarray,
                codes: np.ndarray, u0: float, v0: float, stride: int,
                done: int, r: float) -> None:
    """Trace the rays ``i % stride == 0`` but not ``i % done == 0`` (all
    rays but those for ``stride = 1``; ``done = 0``: none done yet),
    skipping each ray's part inside the FREE disk of radius ``r`` around
    the sensor (see :func:`trace_rays`)."""
    h, w = grid.shape
    for i in range(0, u.shape[0], stride):
        if codes[i] == RETURN_SKIP or (done > 0 and i % done == 0):
            continue
        if r <= 0.0:
            trace_segment(grid, u0, v0, u[i], v[i], 0.0, math.inf)
            continue
        du = u[i] - u0
        dv = v[i] - v0
        length = math.sqrt(du * du + dv * dv)
        if length <= r:
            continue  # the whole ray lies in the FREE disk
        if 0.0 <= u[i] < w and 0.0 <= v[i] < h:
            trace_segment(grid, u[i], v[i], u0, v0, 0.0, 1.0 - r / length)
        else:
            trace_segment(grid, u0, v0, u[i], v[i], r / length, math.inf)


@njit(cache=True, nogil=True)
def trace_rays(u: np.ndarray, v: np.ndarray, codes: np.ndarray, u0: float,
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
    it leaves the disk (:func:`trace_segment` finds that cell exactly) to
    where it leaves the grid. The skipped cells are FREE already, so the map
    equals that of every ray traced in full, cell for cell (tested).

    Args:
        u, v (np.ndarray): float64 (N,) endpoints in cell units.
        codes (np.ndarray): int8 (N,) return classes.
        u0, v0 (float): Sensor in cell units.
        h, w (int): Grid rows and columns.

    Returns:
        np.ndarray: uint8 (H, W) of UNKNOWN / FREE / OCCUPIED.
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
    mark_endpoints(grid, u, v, codes)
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
    return trace_rays(u, v, codes, float(origin_uv[0]), float(origin_uv[1]), h,
                      w)
