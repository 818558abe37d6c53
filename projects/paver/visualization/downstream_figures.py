"""Figures of the downstream analyses: the planning error tail curve
(``tools/analysis/planning_tails.py``) and the checkpoint dynamics
(``tools/analysis/checkpoint_dynamics.py``). Plain arrays in, a PNG out."""
from typing import Dict, Mapping, Sequence, Tuple

import numpy as np

__all__ = ['save_tail_curves', 'save_dynamics_figure']


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')  # headless workers and CI
    import matplotlib.pyplot as plt
    return plt


def save_tail_curves(curves: Mapping[str, Tuple[Sequence[float],
                                                Sequence[float]]],
                     marks: Mapping[str, Dict[float,
                                              float]], path: str) -> str:
    """Mean L2 of the worst q % of samples against q, one line per run.

    Args:
        curves (Mapping): Run name -> (q in percent, increasing; mean
            average L2 in metres), two sequences of one length.
        marks (Mapping): Run name -> {q percent: mean L2} of the reported
            tails (and 100 for all samples), drawn as points.
        path (str): PNG path to write.

    Returns:
        str: ``path``.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=100)
    for i, (name, (q, l2)) in enumerate(curves.items()):
        colour = f'C{i}'
        ax.plot(q, l2, color=colour, label=name)
        pts = marks.get(name, {})
        ax.scatter(list(pts), list(pts.values()), color=colour, s=18, zorder=3)
    ax.set_xscale('log')
    ax.invert_xaxis()  # severity grows to the right
    ax.set_xlabel('worst q % of valid samples (log)')
    ax.set_ylabel('mean average L2 over 1/2/3 s (m)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    ax.set_title('Planning error tail')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def save_dynamics_figure(positions: Sequence[str],
                         rel_l2: Mapping[str, Sequence[float]],
                         cosine: Mapping[str, Sequence[float]],
                         path: str,
                         title: str = '') -> str:
    """Relative L2 change and cosine similarity per parameter group against
    the position in a checkpoint chain, one line per group.

    Args:
        positions (Sequence[str]): Labels of the compared checkpoints, in
            chain order (the reference is not among them).
        rel_l2 (Mapping): Group -> relative L2 change per position.
        cosine (Mapping): Group -> cosine similarity per position.
        path (str): PNG path to write.
        title (str): Figure title (what θ₀, the reference, is).

    Returns:
        str: ``path``.
    """
    plt = _pyplot()
    x = np.arange(len(positions))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    for i, group in enumerate(rel_l2):
        style = dict(color=f'C{i % 10}', marker='o', markersize=4, label=group)
        axes[0].plot(x, rel_l2[group], **style)
        axes[1].plot(x, cosine[group], **style)
    axes[0].set_ylabel('relative L2 change ||θ−θ₀|| / ||θ₀||')
    axes[1].set_ylabel('cosine similarity to θ₀')
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels(positions, rotation=20, ha='right', fontsize=8)
        ax.set_xlabel('checkpoint')
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7, loc='best')
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
