"""BEV drawing primitives on a matplotlib ``Axes`` (LiDAR frame, x right,
y forward up), in the colour scheme every PAVER figure shares:
UNKNOWN grey, FREE white, OCCUPIED black, corridor tinted cyan, rollouts
blue from the ego origin, ego footprint orange; and the legend strip that
names them under a picture.

Matplotlib is only imported inside the functions, so importing this module
costs nothing in data workers.
"""
from typing import Optional, Sequence

import numpy as np

from ..structures import NOMINAL_LIDAR2EGO, BEVGrid
from ..structures.bev_grid import GridLike

__all__ = [
    'EVIDENCE_COLOURS', 'EVIDENCE_LEGEND', 'CORRIDOR_RGBA', 'ROLLOUT_COLOUR',
    'EGO_COLOUR', 'draw_evidence', 'draw_ego', 'draw_rollouts',
    'figure_to_rgb', 'legend_entries', 'add_legend_strip'
]

#: Hex colours of UNKNOWN (0), FREE (1), OCCUPIED (2), indexed by the
#: evidence code of :mod:`projects.paver.structures.conventions`.
EVIDENCE_COLOURS = ('#9a9a9a', '#ffffff', '#111111')
#: Legend labels of the evidence codes, in the order of EVIDENCE_COLOURS.
EVIDENCE_LEGEND = ('Unknown (grey)', 'Free (white)', 'Occupied (black)')
CORRIDOR_RGBA = (0.0, 0.75, 0.85, 0.45)
ROLLOUT_COLOUR = '#3060ff'
EGO_COLOUR = 'orange'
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
    ax.plot(foot[:, 0], foot[:, 1], color=EGO_COLOUR, lw=1.2)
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


def legend_entries(extra: Sequence = ()) -> list:
    """Legend handles of the BEV drawing: the three evidence codes, the
    corridor, the rollouts and the ego footprint, then ``extra`` (matplotlib
    artists with a label, e.g. ``Line2D([], [], color='m', label=...)``)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    handles = [
        Patch(facecolor=colour, edgecolor='0.3', lw=0.6, label=label)
        for colour, label in zip(EVIDENCE_COLOURS, EVIDENCE_LEGEND)
    ]
    handles += [
        Patch(
            facecolor=CORRIDOR_RGBA,
            edgecolor='0.3',
            lw=0.6,
            label='action corridor (cyan)'),
        Line2D([], [], color=ROLLOUT_COLOUR, lw=1.2, label='rollouts (blue)'),
        Line2D([], [], color=EGO_COLOUR, lw=1.2, label='ego (orange)')
    ]
    return handles + list(extra)


def add_legend_strip(image: np.ndarray,
                     handles: Sequence,
                     dpi: float,
                     fontsize: float = 8.0) -> np.ndarray:
    """``image`` with a white strip below it that holds the legend of
    ``handles`` (in as few rows as fit the image's width).

    The picture above the strip is left as it is, pixel for pixel.

    Args:
        image (np.ndarray): (H, W, 3) uint8 RGB, e.g. of
            :func:`figure_to_rgb`.
        handles (Sequence): Labelled matplotlib artists
            (:func:`legend_entries`).
        dpi (float): The picture's resolution, for the text size.
        fontsize (float): Legend font size, points.

    Returns:
        np.ndarray: (H + h, W, 3) uint8, the strip ``h`` pixels high.
    """
    from matplotlib.figure import Figure
    width = image.shape[1]
    row_in = 1.9 * fontsize / 72  # one legend row, inches
    for rows in range(1, len(handles) + 1):  # the fewest rows that fit
        ncol = -(-len(handles) // rows)
        fig = Figure(figsize=(width / dpi, (rows + 0.6) * row_in), dpi=dpi)
        legend = fig.legend(
            handles=handles,
            loc='center',
            ncol=ncol,
            frameon=False,
            fontsize=fontsize,
            handlelength=1.5,
            columnspacing=1.2,
            borderaxespad=0.2)
        strip = figure_to_rgb(fig)
        extent = legend.get_window_extent()
        if extent.width <= width - 4:
            break
    strip = strip[:, :width]
    if strip.shape[1] < width:  # dpi rounding: pad with white
        pad = np.full((strip.shape[0], width - strip.shape[1], 3), 255,
                      np.uint8)
        strip = np.concatenate([strip, pad], 1)
    return np.concatenate([image, strip], 0)
