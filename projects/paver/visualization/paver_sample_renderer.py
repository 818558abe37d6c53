"""One sample's evidence, corridor, targets and predictions as an RGB image
(the picture of ``PaverVisualizationHook``)."""
from typing import Dict, Optional, Tuple

import numpy as np

from ..structures.bev_grid import GridLike
from .bev_drawing import (add_legend_strip, draw_ego, draw_evidence,
                          draw_rollouts, figure_to_rgb, legend_entries)

__all__ = ['SAMPLE_FIELDS', 'render_paver_sample']

#: ``gt_paver`` fields the picture needs (names of
#: :mod:`projects.paver.structures.paver_targets`).
SAMPLE_FIELDS = ('evidence_map', 'corridor_mask', 'action_centers',
                 'risk_target', 'unknown_target', 'target_valid')


def _numpy(value) -> np.ndarray:
    if hasattr(value, 'detach'):  # torch tensor
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def _masked_bce(logit: np.ndarray, target: np.ndarray,
                valid: np.ndarray) -> float:
    """Mean BCE-with-logits over valid entries (nan when none is valid)."""
    if not valid.any():
        return float('nan')
    x = logit[valid].astype(np.float64)
    y = target[valid].astype(np.float64)
    # max(x, 0) - x y + log(1 + exp(-|x|)): stable for large |x|.
    return float(
        np.mean(np.maximum(x, 0) - x * y + np.log1p(np.exp(-np.abs(x)))))


def render_paver_sample(gt: Dict[str, np.ndarray],
                        pred: Optional[Dict[str, np.ndarray]],
                        bev_grid: GridLike,
                        lidar2ego: Optional[np.ndarray] = None,
                        title: str = '',
                        dpi: int = 80,
                        legend: bool = True) -> np.ndarray:
    """Draw one sample's evidence, corridor, targets and predictions.

    Panels (BEV, LiDAR frame, x right, y forward up; colours of
    :mod:`.bev_drawing`): evidence map (unknown grey, free white, occupied
    black) with the corridor tinted cyan, every rollout and the ego
    footprint; then risk target, risk prediction, unknown target, unknown
    prediction at the action centres (colour 0..1, invalid entries as grey
    crosses) over the faded map, with a colour bar of the 0..1 scale.
    Without ``pred`` the prediction panels are left out. A legend strip
    under the panels names every colour.

    Args:
        gt (dict): The :data:`SAMPLE_FIELDS` of one sample:
            ``evidence_map`` (H, W) uint8, ``corridor_mask`` (H, W) bool,
            ``action_centers`` (S, T, 2) LiDAR frame metres,
            ``risk_target``, ``unknown_target`` (S, T) in [0, 1],
            ``target_valid`` (S, T) bool (numpy or torch).
        pred (dict, optional): ``risk_score``, ``unknown_score`` (S, T)
            probabilities; with ``risk_logit`` / ``unknown_logit`` the
            titles give the BCE over valid entries.
        bev_grid (BEVGrid | dict): The grid of the maps.
        lidar2ego (np.ndarray, optional): (4, 4), places the ego footprint
            and the rollout origin; nominal nuScenes mount when None.
        title (str): Figure title.
        dpi (int): Resolution (the figure is 2.5 x 5.6 inches per panel).
        legend (bool): Add the legend strip
            (:func:`.bev_drawing.add_legend_strip`); the panels above it are
            the same pixels without it.

    Returns:
        np.ndarray: RGB image (H_img, W_img, 3) uint8.

    Raises:
        KeyError: naming a missing ``gt`` field.
        ValueError: for centres that are not (S, T, 2) beside
            ``target_valid`` (S, T), or maps off ``bev_grid``.
    """
    from matplotlib.figure import Figure

    g, panels = _panels(gt, pred)
    valid = g['target_valid'].astype(bool)
    centers = g['action_centers']
    # Figure, not pyplot: no global state and no backend switch in the
    # trainer.
    fig = Figure(figsize=(2.5 * (1 + len(panels)), 5.6), dpi=dpi)
    axes = fig.subplots(1, 1 + len(panels), sharex=True, sharey=True)
    corridor = g['corridor_mask'].astype(bool)
    draw_evidence(axes[0], g['evidence_map'], corridor, bev_grid)
    draw_rollouts(axes[0], centers, lidar2ego)
    axes[0].set_title(
        f'evidence + corridor\n{int(corridor.sum())} cells '
        f'({100.0 * corridor.mean():.2f} %)',
        fontsize=8)
    scatter = None
    for ax, (name, values, bce) in zip(axes[1:], panels):
        draw_evidence(ax, g['evidence_map'], corridor, bev_grid, alpha=0.45)
        scatter = _draw_entries(ax, centers.reshape(-1, 2), valid.reshape(-1),
                                _numpy(values).reshape(-1), name, bce)
    for ax in axes:
        draw_ego(ax, lidar2ego)
        ax.tick_params(labelsize=6)
    axes[0].set_ylabel('LiDAR y (m, forward)', fontsize=7)
    # Fixed margins and a separate colour-bar axis keep all panels one size.
    fig.subplots_adjust(
        left=0.05, right=0.93, bottom=0.06, top=0.86, wspace=0.12)
    if scatter is not None:
        bar = fig.colorbar(
            scatter, cax=fig.add_axes([0.945, 0.2, 0.012, 0.55]))
        # Above the bar: beside it the narrow figure has no room.
        bar.ax.set_title('risk /\nunknown\n(0-1)', fontsize=6)
        bar.ax.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    image = figure_to_rgb(fig)
    if not legend:
        return image
    return add_legend_strip(image, legend_entries(_entry_legend()), dpi)


def _entry_legend() -> list:
    """Legend handles of the entry panels' markers."""
    from matplotlib.lines import Line2D
    return [
        Line2D([], [],
               ls='',
               marker='o',
               markersize=5,
               color='#cc4778',
               label='entry, coloured by the bar'),
        Line2D([], [],
               ls='',
               marker='x',
               markersize=5,
               color='0.5',
               label='invalid entry (grey x)')
    ]


def _panels(gt: Dict[str, np.ndarray],
            pred: Optional[Dict[str, np.ndarray]]) -> Tuple[dict, list]:
    """``gt`` as numpy, checked, and the entry panels ``(name, values (S,
    T), BCE or None)``: risk target, [risk predicted,] unknown target,
    [unknown predicted]."""
    for key in SAMPLE_FIELDS:
        if key not in gt:
            raise KeyError(f'render_paver_sample: gt has no {key!r} (found '
                           f'{sorted(gt)})')
    g = {k: _numpy(v) for k, v in gt.items()}
    p = None if pred is None else {k: _numpy(v) for k, v in pred.items()}
    valid = g['target_valid'].astype(bool)
    centers = g['action_centers']
    if centers.shape[-1:] != (2, ) or centers.shape[:-1] != valid.shape:
        raise ValueError('render_paver_sample: action_centers must be (S, T, '
                         f'2) and target_valid (S, T), got {centers.shape}, '
                         f'{valid.shape}')
    panels = [('risk target', g['risk_target'], None),
              ('unknown target', g['unknown_target'], None)]
    if p is not None:
        panels.insert(1, ('risk predicted', p['risk_score'],
                          _masked_bce(p['risk_logit'], g['risk_target'], valid)
                          if 'risk_logit' in p else None))
        panels.append(('unknown predicted', p['unknown_score'],
                       _masked_bce(p['unknown_logit'], g['unknown_target'],
                                   valid) if 'unknown_logit' in p else None))
    return g, panels


def _draw_entries(ax, centers: np.ndarray, valid: np.ndarray,
                  values: np.ndarray, name: str, bce: Optional[float]):
    """One entry panel: ``values`` (S*T,) in [0, 1] at the valid
    ``centers`` (S*T, 2), invalid ones as grey crosses, the mean (and BCE)
    in the title; returns the scatter for the colour bar."""
    scatter = ax.scatter(
        centers[valid, 0],
        centers[valid, 1],
        c=values[valid],
        cmap='plasma',
        vmin=0.0,
        vmax=1.0,
        s=14,
        edgecolors='none',
        zorder=3)
    if (~valid).any():
        ax.scatter(
            centers[~valid, 0],
            centers[~valid, 1],
            marker='x',
            color='0.5',
            s=8,
            linewidths=0.6,
            zorder=3)
    mean = float(values[valid].mean()) if valid.any() else float('nan')
    sub = f'mean {mean:.3f}' + ('' if bce is None else f', BCE {bce:.3f}')
    ax.set_title(f'{name}\n{sub}', fontsize=8)
    return scatter
