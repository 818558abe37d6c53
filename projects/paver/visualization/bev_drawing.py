"""BEV drawing primitives on a matplotlib ``Axes`` (LiDAR frame, x right,
y forward up), in the colour scheme every PAVER figure shares:
UNKNOWN grey, FREE white, OCCUPIED black, corridor tinted cyan, rollouts
blue from the ego origin, ego footprint orange.

Matplotlib is only imported inside the functions, so importing this module
costs nothing in data workers.
"""
from typing import Optional

import numpy as np

from ..structures import NOMINAL_LIDAR2EGO, BEVGrid
from ..structures.bev_grid import GridLike

__all__ = [
    'EVIDENCE_COLOURS', 'CORRIDOR_RGBA', 'ROLLOUT_COLOUR', 'draw_evidence',
    'draw_ego', 'draw_rollouts', 'figure_to_rgb'
]

#: Hex colours of UNKNOWN (0), FREE (1), OCCUPIED (2), indexed by the
#: evidence code of :mod:`projects.paver.structures.conventions`.
EVIDENCE_COLOURS = ('#9a9a9a', '#ffffff', '#111111')
CORRIDOR_RGBA = (0.0, 0.75, 0.85, 0.45)
ROLLOUT_COLOUR = '#3060ff'
# nuScenes ego (Renault Zoe) footprint in the ego frame, metres: rear bumper
# 0.657 m behind the rear axle, 4.084 m x 1.73 m.
_EGO_FOOTPRINT = np.array([[-0.657, -0.865], [3.427, -0.865], [3.427, 0.865],
                           [-0.657, 0.865], [-0.657, -0.865]])


def draw_evidence(ax,
                  evidence: np.ndarray,
                  corridor: Optional[np.ndarray],
                  bev_grid: GridLike,
                  alpha: float = 1.0) -> None:
    """Evidence map (H, W) uint8 and, if given, the corridor (H, W) bool.

    Rows are y with row 0 at y_min (behind the car), hence ``origin='lower'``.
    ``alpha`` < 1 fades the map (a background for scatter panels).

    Args:
        ax (matplotlib.axes.Axes): Target axes.
        evidence (np.ndarray): (H, W) uint8 evidence codes.
        corridor (np.ndarray, optional): (H, W) bool corridor mask.
        bev_grid (BEVGrid | dict): The grid of both maps; gives the extent.
        alpha (float): Opacity of the evidence map.

    Raises:
        ValueError: when a map is not (H, W) of ``bev_grid``.
    """
    from matplotlib.colors import ListedColormap
    grid = BEVGrid.build(bev_grid)
    for name, value in (('evidence map', evidence), ('corridor', corridor)):
        if value is not None and tuple(np.shape(value)) != grid.bev_hw:
            raise ValueError(f'draw_evidence: the {name} has shape '
                             f'{tuple(np.shape(value))}, the BEV grid is '
                             f'{grid.bev_hw}')
    extent = grid.extent
    ax.imshow(
        evidence,
        origin='lower',
        extent=extent,
        interpolation='nearest',
        cmap=ListedColormap(list(EVIDENCE_COLOURS)),
        vmin=0,
        vmax=2,
        alpha=alpha)
    if corridor is not None:
        tint = np.zeros(corridor.shape + (4, ))
        tint[corridor.astype(bool)] = CORRIDOR_RGBA
        ax.imshow(tint, origin='lower', extent=extent, interpolation='nearest')
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect('equal')


def _ego_to_lidar(lidar2ego: Optional[np.ndarray]) -> np.ndarray:
    if lidar2ego is None:
        lidar2ego = NOMINAL_LIDAR2EGO
    return np.linalg.inv(np.asarray(lidar2ego, dtype=np.float64))


def draw_ego(ax, lidar2ego: Optional[np.ndarray] = None) -> np.ndarray:
    """Draw the ego footprint.

    Args:
        ax (matplotlib.axes.Axes): Target axes.
        lidar2ego (np.ndarray, optional): (4, 4); the nominal nuScenes mount
            :data:`~projects.paver.structures.NOMINAL_LIDAR2EGO` when None.

    Returns:
        np.ndarray: The ego origin (rear axle), LiDAR frame, metres, (2,).
    """
    ego2lidar = _ego_to_lidar(lidar2ego)
    n = len(_EGO_FOOTPRINT)
    foot = np.c_[_EGO_FOOTPRINT, np.zeros(n), np.ones(n)] @ ego2lidar.T
    ax.plot(foot[:, 0], foot[:, 1], color='orange', lw=1.2)
    return ego2lidar[:2, 3]


def draw_rollouts(ax,
                  centers: np.ndarray,
                  lidar2ego: Optional[np.ndarray] = None,
                  lw: float = 0.7) -> None:
    """Every rollout (S, T, 2), LiDAR frame metres, as a line from the ego
    origin (``lidar2ego`` as in :func:`draw_ego`)."""
    origin = _ego_to_lidar(lidar2ego)[:2, 3]
    for slot in np.asarray(centers):
        path = np.vstack([origin, slot])
        ax.plot(path[:, 0], path[:, 1], color=ROLLOUT_COLOUR, lw=lw, alpha=0.8)


def figure_to_rgb(fig) -> np.ndarray:
    """Render a matplotlib figure with the Agg canvas: (H, W, 3) uint8 RGB."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    canvas = fig.canvas if isinstance(
        fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
