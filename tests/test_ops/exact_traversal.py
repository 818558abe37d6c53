"""Exact rational reference of the evidence-map traversal (tests only).

Independent of the kernel's arithmetic: every float endpoint is taken as
the exact rational it stores (``fractions.Fraction``), and the crossed cells
follow from the definition, not from a stepping rule
(:func:`crossed_cells_fraction`; :func:`crossed_cells_exact` is the same
rationals over one common denominator, in integers, ~10x faster). A
segment ``O -> P`` *crosses* a cell when it spends a positive length in
it. The breakpoints of the segment are the parameters ``t`` of every grid
line strictly inside it (plus 0 and 1); between two consecutive
breakpoints the segment lies in one cell, read off at the interval's
midpoint with ``floor`` (cells are half-open, so a segment along the line
``u = k`` lies in column ``k``). Consequences the kernel must match: a
segment through a lattice point goes diagonally (the two side cells only
touch it at a point), and a segment ending exactly on a grid line does not
enter the cell beyond it.
"""
import math
from fractions import Fraction
from typing import Sequence, Set, Tuple

import numpy as np

from projects.paver.structures.conventions import FREE, OCCUPIED, UNKNOWN

RETURN_SKIP, RETURN_GROUND, RETURN_OBSTACLE = 0, 1, 2


def crossed_cells_fraction(u0: float, v0: float, u1: float, v1: float, h: int,
                           w: int) -> Set[Tuple[int, int]]:
    """In-grid ``(row, col)`` cells the segment crosses, in Fractions.

    The definition written out directly (slow: one Fraction per line).

    Args:
        u0, v0, u1, v1 (float): Segment ends in cell units (floats, taken
            exactly).
        h, w (int): Grid rows and columns.

    Returns:
        set[tuple[int, int]]: The crossed cells inside the grid.
    """
    a = [Fraction(x) for x in (u0, v0)]
    b = [Fraction(x) for x in (u1, v1)]
    d = [b[0] - a[0], b[1] - a[1]]
    if d[0] == 0 and d[1] == 0:
        return set()
    breaks = {Fraction(0), Fraction(1)}
    for axis, n in ((0, w), (1, h)):
        if d[axis] == 0:
            continue
        lo, hi = sorted((a[axis], b[axis]))
        # Lines outside [0, n] only separate cells outside the grid.
        for k in range(
                max(math.floor(lo) + 1, 0),
                min(math.ceil(hi) - 1, n) + 1):
            breaks.add((k - a[axis]) / d[axis])
    breaks = sorted(breaks)
    cells = set()
    for t0, t1 in zip(breaks, breaks[1:]):
        mid = (t0 + t1) / 2
        col = math.floor(a[0] + mid * d[0])
        row = math.floor(a[1] + mid * d[1])
        if 0 <= col < w and 0 <= row < h:
            cells.add((row, col))
    return cells


def crossed_cells_exact(u0: float, v0: float, u1: float, v1: float, h: int,
                        w: int) -> Set[Tuple[int, int]]:
    """:func:`crossed_cells_fraction`, the same rationals over one common
    denominator (Python integers, so ~20x faster; tested equal).

    The four ends are ``A / S`` with ``S`` the largest of their Fraction
    denominators (all powers of two); every breakpoint is ``N / C`` with
    ``C = |dA * dB|`` (or ``|dA|`` on an axis-parallel segment), so sorting
    and the midpoints' ``floor`` are integer operations.
    """
    ends = [Fraction(x) for x in (u0, v0, u1, v1)]
    s = max(f.denominator for f in ends)
    a0, b0, a1, b1 = (f.numerator * (s // f.denominator) for f in ends)
    da, db = a1 - a0, b1 - b0
    if da == 0 and db == 0:
        return set()
    c = abs(da * db) or abs(da) or abs(db)
    breaks = {0, c}
    for p0, dp, n in ((a0, da, w), (b0, db, h)):
        if dp == 0:
            continue
        lo, hi = sorted((p0, p0 + dp))
        # lines k with lo < k * s < hi, within [0, n]
        for k in range(max(lo // s + 1, 0), min(-(-hi // s) - 1, n) + 1):
            breaks.add((k * s - p0) * c // dp)  # exact: dp divides c
    breaks = sorted(breaks)
    cells = set()
    for t0, t1 in zip(breaks, breaks[1:]):
        m = t0 + t1  # midpoint = m / (2 c)
        col = (a0 * 2 * c + m * da) // (2 * c * s)
        row = (b0 * 2 * c + m * db) // (2 * c * s)
        if 0 <= col < w and 0 <= row < h:
            cells.add((row, col))
    return cells


def exact_evidence_map(u: np.ndarray, v: np.ndarray, codes: np.ndarray,
                       origin_uv: Tuple[float, float],
                       hw: Sequence[int]) -> np.ndarray:
    """The evidence map of :func:`trace_evidence`'s inputs, exactly.

    Marking (docs/method.md section 3): every cast ray frees the cells it
    crosses, a ground return also its endpoint cell, then obstacle endpoint
    cells inside the grid become OCCUPIED.

    Args:
        u, v (np.ndarray): Endpoints in cell units, (N,).
        codes (np.ndarray): (N,) return classes (0 skip, 1 ground,
            2 obstacle).
        origin_uv (tuple[float, float]): Sensor in cell units.
        hw (Sequence[int]): ``(H, W)``.

    Returns:
        np.ndarray: uint8 (H, W) UNKNOWN / FREE / OCCUPIED.
    """
    h, w = hw
    grid = np.full((h, w), UNKNOWN, np.uint8)
    for i in np.flatnonzero(np.asarray(codes) != RETURN_SKIP):
        for r, c in crossed_cells_exact(origin_uv[0], origin_uv[1], u[i], v[i],
                                        h, w):
            grid[r, c] = FREE
    for code, value in ((RETURN_GROUND, FREE), (RETURN_OBSTACLE, OCCUPIED)):
        for i in np.flatnonzero(np.asarray(codes) == code):
            if 0 <= u[i] < w and 0 <= v[i] < h:
                grid[math.floor(v[i]), math.floor(u[i])] = value
    return grid
