"""The BEV grid: range, size and every coordinate conversion on it.

Convention (VAD / BEVFormer, docs/method.md section 1): LiDAR frame, +x right,
+y forward. A BEV array ``(H, W)`` has rows along y (row 0 at ``y_min``,
behind the car) and columns along x (column 0 at ``x_min``); the flattened
query index is ``q = row * W + col``. Cells need not be square.

numpy only: the arithmetic also runs unchanged on torch tensors where a
method says so.
"""
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

GridLike = Union['BEVGrid', Mapping[str, Any]]

#: The downstream models' BEV ranges (LiDAR frame, metres), stated here once
#: for the transfer targets; configs state their own grid.
#: hustvl/VAD (Tiny, Base), GenAD and Bench2DriveZoo's VAD: x [-15, 15),
#: y [-30, 30), z [-2, 2).
VAD_POINT_CLOUD_RANGE = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)
#: Bench2DriveZoo's UniAD: x, y [-51.2, 51.2), z [-5, 3).
UNIAD_B2D_POINT_CLOUD_RANGE = (-51.2, -51.2, -5.0, 51.2, 51.2, 3.0)


class BEVGrid:
    """A BEV grid over a LiDAR-frame range.

    Args:
        point_cloud_range (Sequence[float]): ``(x_min, y_min, z_min, x_max,
            y_max, z_max)``, LiDAR frame, metres; x and y half-open.
        bev_hw (Sequence[int]): ``(H, W)``: rows along y, columns along x.

    Raises:
        ValueError: for a range without 6 values, an empty axis or a
            non-positive size.
    """

    def __init__(self, point_cloud_range: Sequence[float],
                 bev_hw: Sequence[int]) -> None:
        pcr = tuple(float(v) for v in point_cloud_range)
        if len(pcr) != 6:
            raise ValueError('BEVGrid: point_cloud_range must be (x_min, '
                             'y_min, z_min, x_max, y_max, z_max), got '
                             f'{tuple(point_cloud_range)!r}')
        if not (pcr[3] > pcr[0] and pcr[4] > pcr[1] and pcr[5] > pcr[2]):
            raise ValueError(f'BEVGrid: point_cloud_range is empty along an '
                             f'axis: {pcr}')
        hw = tuple(int(v) for v in bev_hw)
        if len(hw) != 2 or min(hw) <= 0 or hw != tuple(bev_hw):
            raise ValueError('BEVGrid: bev_hw must be two positive integers '
                             f'(H, W), got {tuple(bev_hw)!r}')
        self.point_cloud_range: Tuple[float, ...] = pcr
        self.x_min, self.y_min, self.z_min = pcr[:3]
        self.x_max, self.y_max, self.z_max = pcr[3:]
        self.bev_hw: Tuple[int, int] = hw
        self.h, self.w = hw

    @classmethod
    def build(cls, grid: GridLike) -> 'BEVGrid':
        """A grid from a ``BEVGrid`` or a config dict ``dict(point_cloud_range
        =..., bev_hw=...)``."""
        if isinstance(grid, BEVGrid):
            return grid
        if not isinstance(
                grid, Mapping) or set(grid) != {'point_cloud_range', 'bev_hw'}:
            raise ValueError('BEVGrid.build: expected a BEVGrid or dict('
                             'point_cloud_range=..., bev_hw=...), got '
                             f'{grid!r}')
        return cls(grid['point_cloud_range'], grid['bev_hw'])

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> 'BEVGrid':
        """The grid a config states once: its top-level ``bev_grid``, set in
        the model ``_base_`` file.

        Args:
            cfg (Mapping): A full config (``mmengine.Config``) or its dict.

        Raises:
            KeyError: naming the config's file when it has no ``bev_grid``.
        """
        grid = cfg.get('bev_grid')
        if grid is None:
            raise KeyError(
                f"config {getattr(cfg, 'filename', None) or ''} has no "
                'top-level bev_grid (dict(point_cloud_range=[6 values], '
                'bev_hw=(H, W)), defined in configs/paver/_base_/models/)')
        return cls.build(grid)

    def to_dict(self) -> Dict[str, list]:
        """The config form, ``dict(point_cloud_range=[6], bev_hw=[H, W])``."""
        return dict(
            point_cloud_range=list(self.point_cloud_range),
            bev_hw=list(self.bev_hw))

    # ----------------------------------------------------------- geometry
    @property
    def size_x(self) -> float:
        """Extent along x, metres."""
        return self.x_max - self.x_min

    @property
    def size_y(self) -> float:
        """Extent along y, metres."""
        return self.y_max - self.y_min

    @property
    def cell_size(self) -> Tuple[float, float]:
        """``(dx, dy)``, metres per column and per row."""
        return self.size_x / self.w, self.size_y / self.h

    @property
    def num_cells(self) -> int:
        """``H * W``: the number of BEV queries."""
        return self.h * self.w

    @property
    def extent(self) -> Tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)``: matplotlib ``imshow`` extent
        (with ``origin='lower'``)."""
        return (self.x_min, self.x_max, self.y_min, self.y_max)

    def cell_centers(self) -> Tuple[np.ndarray, np.ndarray]:
        """Metric cell centres.

        Returns:
            tuple[np.ndarray, np.ndarray]: ``x`` (H, W) and ``y`` (H, W)
            float64, LiDAR frame, metres: ``x = x_min + (col + 0.5) dx``,
            ``y = y_min + (row + 0.5) dy``.
        """
        xs = self.x_min + (np.arange(self.w) + 0.5) * self.size_x / self.w
        ys = self.y_min + (np.arange(self.h) + 0.5) * self.size_y / self.h
        return np.meshgrid(xs, ys, indexing='xy')

    def to_cell_units(self, x: np.ndarray,
                      y: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """LiDAR-frame metres to continuous cell units.

        Args:
            x, y (np.ndarray): LiDAR frame, metres, any shape.

        Returns:
            tuple[np.ndarray, np.ndarray]: float64 ``u`` (column units,
            ``[0, W)`` inside) and ``v`` (row units, ``[0, H)`` inside).
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return ((x - self.x_min) / self.size_x * self.w,
                (y - self.y_min) / self.size_y * self.h)

    def cell_indices(
            self, x: np.ndarray,
            y: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cell holding each point, from :meth:`to_cell_units`.

        The in-range test is made on the cell units (``0 <= u < W``,
        ``0 <= v < H``), the same test as the evidence kernel's, so a point
        and the cell it marks always agree.

        Args:
            x, y (np.ndarray): LiDAR frame, metres, any shape.

        Returns:
            tuple[np.ndarray, np.ndarray, np.ndarray]: ``rows`` and ``cols``
            int64 (0 where out of range) and ``inside`` bool, each the shape
            of ``x``; NaN is out of range.
        """
        u, v = self.to_cell_units(x, y)
        inside = (u >= 0) & (u < self.w) & (v >= 0) & (v < self.h)
        cols = np.where(inside, np.floor(np.where(inside, u, 0)), 0)
        rows = np.where(inside, np.floor(np.where(inside, v, 0)), 0)
        return rows.astype(np.int64), cols.astype(np.int64), inside

    def to_grid_sample(self, x, y):
        """LiDAR-frame metres to ``grid_sample`` coordinates.

        ``gx = (x - x_min) / (x_max - x_min) * 2 - 1``, same for y; with
        ``align_corners=False``, -1 and 1 are the outer grid edges. Works on
        numpy arrays and torch tensors alike (returns the input's type).

        Returns:
            tuple: ``(gx, gy)``, each the shape of ``x``.
        """
        return ((x - self.x_min) / self.size_x * 2 - 1,
                (y - self.y_min) / self.size_y * 2 - 1)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """bool mask: ``x_min <= x < x_max`` and ``y_min <= y < y_max``."""
        x = np.asarray(x)
        y = np.asarray(y)
        return ((x >= self.x_min) & (x < self.x_max) & (y >= self.y_min)
                & (y < self.y_max))

    def forward_mask(self, lidar2ego: np.ndarray) -> np.ndarray:
        """Cells whose centre lies ahead of the ego origin (ego x > 0).

        Args:
            lidar2ego (np.ndarray): (4, 4) LiDAR -> ego transform. Cell
                centres are taken at LiDAR z = 0.

        Returns:
            np.ndarray: bool (H, W).
        """
        mat = np.asarray(lidar2ego, dtype=np.float64)
        if mat.shape != (4, 4):
            raise ValueError('BEVGrid.forward_mask: lidar2ego must be (4, 4), '
                             f'got {mat.shape}')
        x, y = self.cell_centers()
        return mat[0, 0] * x + mat[0, 1] * y + mat[0, 3] > 0

    # -------------------------------------------------------- comparison
    def differences(self, other: GridLike) -> List[str]:
        """Human-readable differences to another grid (empty if equal)."""
        other = BEVGrid.build(other)
        diffs = []
        if self.bev_hw != other.bev_hw:
            diffs.append(f'bev_hw {self.bev_hw} != {other.bev_hw}')
        if self.point_cloud_range != other.point_cloud_range:
            diffs.append(f'point_cloud_range {self.point_cloud_range} != '
                         f'{other.point_cloud_range}')
        return diffs

    def check_equal(self,
                    other: GridLike,
                    what: str = 'grid',
                    other_what: Optional[str] = None) -> None:
        """Raise ``ValueError`` naming ``what`` / ``other_what`` and every
        differing value unless the grids are equal."""
        diffs = self.differences(other)
        if diffs:
            raise ValueError(f'BEV grids differ: {what} vs '
                             f'{other_what or "other"}: ' + '; '.join(diffs))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BEVGrid):
            return NotImplemented
        return not self.differences(other)

    def __hash__(self) -> int:
        return hash((self.point_cloud_range, self.bev_hw))

    def __repr__(self) -> str:
        dx, dy = self.cell_size
        return (f'BEVGrid(point_cloud_range={list(self.point_cloud_range)}, '
                f'bev_hw={self.bev_hw}, cell={dx:g} x {dy:g} m)')
