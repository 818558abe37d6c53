"""Coarse local ground height from the lowest LiDAR returns (numba).

The obstacle test of the evidence map compares each return with the ground
*near it*, not with one fixed height: on the real nuScenes demo sweep the road
12-19 m ahead lies 0.3-0.5 m above the ground under the car in the LiDAR frame
(sensor pitch plus road slope), so a fixed threshold paints the ground rings
there as occupied arcs; the raised sidewalk on its left (0.3-0.35 m above the
road, behind a curb) would be painted the same way by a neighbourhood-minimum
ground.

Estimate (LiDAR frame, metres): a coarse xy grid of square cells covers the
BEV range grown by a margin; each cell keeps the lowest z of the usable
returns in it; the ground is the *slope-limited lower envelope* of those
values, ``g(c) = min_n (lowest(n) + max_slope * dist(c, n))``: the highest
surface that stays below every lowest return and rises no faster than
``max_slope``. So a sloped road or a flat raised sidewalk is followed (their
own lowest returns are the envelope), a curb or any face steeper than
``max_slope`` stands above it, and a cell that holds only an obstacle (a wall
face, the side of a truck) takes the ground seen next to it plus at most
``max_slope`` per metre. ``dist`` is the 8-neighbour chamfer distance
(orthogonal step ``cell``, diagonal ``cell * sqrt(2)``), computed exactly for
that metric by two raster passes.

With no usable return on the grid the estimate is ``inf`` everywhere (one
return makes it finite everywhere): the ground is unknown, and the evidence
map casts no ray for such returns (they are not evidence).
"""
import math
from typing import Tuple

import numpy as np
from numba import njit

from projects.paver.structures.bev_grid import BEVGrid, GridLike

__all__ = [
    'ground_grid_shape', 'lowest_return_ground', 'slope_limited_envelope'
]


def ground_grid_shape(bev_grid: GridLike, cell: float,
                      margin: float) -> Tuple[int, int]:
    """Rows and columns of the coarse ground grid.

    Args:
        bev_grid (dict | BEVGrid): The BEV grid the ground grid covers.
        cell (float): Side of a coarse ground cell, metres, > 0.
        margin (float): Growth of the BEV range on every side, metres, >= 0.

    Returns:
        tuple[int, int]: ``(rows, cols)`` of the ground grid (rows index y),
        starting at ``(x_min - margin, y_min - margin)``.
    """
    if not cell > 0:
        raise ValueError(f'ground cell must be > 0 m, got {cell}')
    if not margin >= 0:
        raise ValueError(f'ground margin must be >= 0 m, got {margin}')
    grid = BEVGrid.build(bev_grid)
    cols = max(1, int(np.ceil((grid.size_x + 2 * margin) / cell)))
    rows = max(1, int(np.ceil((grid.size_y + 2 * margin) / cell)))
    return rows, cols


@njit(cache=True)
def slope_limited_envelope(lowest: np.ndarray, cell: float,
                           max_slope: float) -> np.ndarray:
    """``g(c) = min_n (lowest(n) + max_slope * chamfer_dist(c, n))``.

    Args:
        lowest (np.ndarray): float64 (rows, cols) lowest z per cell, metres;
            ``inf`` for empty cells.
        cell (float): Cell side, metres.
        max_slope (float): Largest ground rise per metre, >= 0.

    Returns:
        np.ndarray: float64 (rows, cols) ground z; ``inf`` only when every
        cell is empty.
    """
    rows, cols = lowest.shape
    g = lowest.copy()
    a = max_slope * cell  # rise allowed over one orthogonal step
    b = max_slope * cell * math.sqrt(2.0)  # ... and one diagonal step
    # Forward pass: neighbours above and to the left.
    for r in range(rows):
        for c in range(cols):
            m = g[r, c]
            if c > 0 and g[r, c - 1] + a < m:
                m = g[r, c - 1] + a
            if r > 0:
                if g[r - 1, c] + a < m:
                    m = g[r - 1, c] + a
                if c > 0 and g[r - 1, c - 1] + b < m:
                    m = g[r - 1, c - 1] + b
                if c + 1 < cols and g[r - 1, c + 1] + b < m:
                    m = g[r - 1, c + 1] + b
            g[r, c] = m
    # Backward pass: neighbours below and to the right.
    for r in range(rows - 1, -1, -1):
        for c in range(cols - 1, -1, -1):
            m = g[r, c]
            if c + 1 < cols and g[r, c + 1] + a < m:
                m = g[r, c + 1] + a
            if r + 1 < rows:
                if g[r + 1, c] + a < m:
                    m = g[r + 1, c] + a
                if c + 1 < cols and g[r + 1, c + 1] + b < m:
                    m = g[r + 1, c + 1] + b
                if c > 0 and g[r + 1, c - 1] + b < m:
                    m = g[r + 1, c - 1] + b
            g[r, c] = m
    return g


@njit(cache=True)
def lowest_return_ground(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray,
                         usable: np.ndarray, gx_min: float, gy_min: float,
                         cell: float, rows: int, cols: int,
                         max_slope: float) -> np.ndarray:
    """Ground height grid from returns (the evidence kernel inlines this).

    Args:
        xs, ys, zs (np.ndarray): Return coordinates, LiDAR frame, metres,
            shape (N,).
        usable (np.ndarray): bool (N,), returns allowed to shape the ground
            (finite, not a self-return).
        gx_min, gy_min (float): Lower corner of the ground grid, metres.
        cell (float): Side of a ground cell, metres.
        rows, cols (int): Ground grid shape (rows index y).
        max_slope (float): Largest ground rise per metre.

    Returns:
        np.ndarray: float64 (rows, cols) ground z, LiDAR frame, metres
        (``inf`` when no usable return lies on the grid). Returns outside
        the ground grid do not contribute.
    """
    lowest = np.full((rows, cols), np.inf)
    for i in range(xs.shape[0]):
        if not usable[i]:
            continue
        fc = (xs[i] - gx_min) / cell
        fr = (ys[i] - gy_min) / cell
        if 0.0 <= fc < cols and 0.0 <= fr < rows:
            if zs[i] < lowest[int(fr), int(fc)]:
                lowest[int(fr), int(fc)] = zs[i]
    return slope_limited_envelope(lowest, cell, max_slope)
