"""BEV drawing primitives on a matplotlib ``Axes`` (LiDAR frame, x right,
y forward up), in the colour scheme of ``tools/visualize_targets.py``:
UNKNOWN grey, FREE white, OCCUPIED black, corridor tinted cyan, rollouts
blue from the ego origin, ego footprint orange.

Matplotlib is only imported inside the functions, so importing this module
costs nothing in data workers.
"""
from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = [
    'EVIDENCE_COLOURS', 'CORRIDOR_RGBA', 'ROLLOUT_COLOUR', 'bev_extent',
    'draw_evidence', 'draw_ego', 'draw_rollouts', 'figure_to_rgb'
]

#: Hex colours of UNKNOWN (0), FREE (1), OCCUPIED (2).
EVIDENCE_COLOURS = ('#9a9a9a', '#ffffff', '#111111')
CORRIDOR_RGBA = (0.0, 0.75, 0.85, 0.45)
ROLLOUT_COLOUR = '#3060ff'
# nuScenes ego (Renault Zoe) footprint in the ego frame, metres: rear bumper
# 0.657 m behind the rear axle, 4.084 m x 1.73 m.
_EGO_FOOTPRINT = np.array([[-0.657, -0.865], [3.427, -0.865], [3.427, 0.865],
                           [-0.657, 0.865], [-0.657, -0.865]])


def bev_extent(point_cloud_range: Sequence[float]) -> Tuple[float, ...]:
    """``imshow`` extent ``(x_min, x_max, y_min, y_max)`` of a 6-value range."""
    x_min, y_min, _, x_max, y_max, _ = (float(v) for v in point_cloud_range)
    return (x_min, x_max, y_min, y_max)


def draw_evidence(ax, evidence: np.ndarray,
                  corridor: Optional[np.ndarray],
                  point_cloud_range: Sequence[float],
                  alpha: float = 1.0) -> None:
    """Evidence map (H, W) uint8 and, if given, the corridor (H, W) bool.

    Rows are y with row 0 at y_min (behind the car), hence ``origin='lower'``.
    ``alpha`` < 1 fades the map (a background for scatter panels).
    """
    from matplotlib.colors import ListedColormap
    extent = bev_extent(point_cloud_range)
    ax.imshow(evidence, origin='lower', extent=extent, interpolation='nearest',
              cmap=ListedColormap(list(EVIDENCE_COLOURS)), vmin=0, vmax=2,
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
        # Nominal nuScenes mount: ego +x forward is LiDAR +y, 0.94 m lever arm.
        lidar2ego = np.array([[0., 1., 0., 0.94], [-1., 0., 0., 0.],
                              [0., 0., 1., 1.84], [0., 0., 0., 1.]])
    return np.linalg.inv(np.asarray(lidar2ego, dtype=np.float64))


def draw_ego(ax, lidar2ego: Optional[np.ndarray] = None) -> np.ndarray:
    """Ego footprint; returns the ego origin (rear axle) in the LiDAR frame (2,)."""
    ego2lidar = _ego_to_lidar(lidar2ego)
    n = len(_EGO_FOOTPRINT)
    foot = np.c_[_EGO_FOOTPRINT, np.zeros(n), np.ones(n)] @ ego2lidar.T
    ax.plot(foot[:, 0], foot[:, 1], color='orange', lw=1.2)
    return ego2lidar[:2, 3]


def draw_rollouts(ax, centers: np.ndarray,
                  lidar2ego: Optional[np.ndarray] = None,
                  lw: float = 0.7) -> None:
    """Every rollout (S, T, 2), LiDAR frame metres, as a line from the ego origin."""
    origin = _ego_to_lidar(lidar2ego)[:2, 3]
    for slot in np.asarray(centers):
        path = np.vstack([origin, slot])
        ax.plot(path[:, 0], path[:, 1], color=ROLLOUT_COLOUR, lw=lw, alpha=0.8)


def figure_to_rgb(fig) -> np.ndarray:
    """Render a matplotlib figure with the Agg canvas: (H, W, 3) uint8 RGB."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
