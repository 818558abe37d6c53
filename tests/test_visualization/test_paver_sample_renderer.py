"""The hook's sample picture: what it holds, and its input checks."""
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine.config import Config

from projects.paver.structures import BEVGrid
from projects.paver.visualization import render_paver_sample

PROJECT_ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY_CFG = osp.join(PROJECT_ROOT, 'configs', 'paver', '_base_', 'models',
                    'paver_vad-tiny.py')
BEV, S, T = 20, 4, 3
# VAD-Tiny's range at BEV x BEV cells.
GRID = BEVGrid(
    BEVGrid.build(Config.fromfile(TINY_CFG).bev_grid).point_cloud_range,
    (BEV, BEV))
# Rendered size: 2.5 in per panel x 5.6 in at 80 dpi (448 rows), and the
# legend strip under it (1 row of entries at 1000 px, 2 at 600 px).
PANELS_HEIGHT = 448
FULL_SHAPE, TARGETS_ONLY_SHAPE = (475, 1000, 3), (491, 600, 3)


def _gt(seed: int = 0, occupied: bool = True) -> dict:
    g = torch.Generator().manual_seed(seed)
    evidence = torch.ones(BEV, BEV, dtype=torch.uint8)  # FREE
    if occupied:
        evidence[12:, :] = 2  # the far half OCCUPIED
    evidence[:4] = 0  # UNKNOWN behind
    corridor = torch.zeros(BEV, BEV, dtype=torch.bool)
    corridor[10:16, 8:12] = True
    centers = torch.stack(
        torch.meshgrid(
            torch.linspace(-3, 3, S), torch.linspace(2, 20, T), indexing='ij'),
        -1)
    return dict(
        evidence_map=evidence,
        corridor_mask=corridor,
        action_centers=centers,
        risk_target=torch.rand(S, T, generator=g),
        unknown_target=torch.rand(S, T, generator=g),
        target_valid=torch.rand(S, T, generator=g) > 0.2)


def _count(img: np.ndarray, rgb, tol: int = 12) -> int:
    return int((np.abs(img.astype(int) - rgb).max(-1) <= tol).sum())


def test_render_content():
    gt = _gt()
    img = render_paver_sample(gt, None, GRID, title='t')
    assert img.shape == TARGETS_ONLY_SHAPE and img.dtype == np.uint8
    free = render_paver_sample(
        dict(gt, evidence_map=_gt(occupied=False)['evidence_map']), None, GRID)
    # The occupied half shows as #111111 in every panel (faded in two).
    assert _count(img, (17, 17, 17)) > _count(free, (17, 17, 17)) + 2000
    # The corridor tint (cyan over white) and the plasma colours are there.
    tinted = np.array([255, 255, 255]) * 0.55 + np.array([0, 191, 217]) * 0.45
    assert _count(img, tinted, 20) > 100
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    with pytest.raises(KeyError, match='corridor_mask'):
        render_paver_sample(
            {k: v
             for k, v in gt.items() if k != 'corridor_mask'}, None, GRID)
    with pytest.raises(ValueError, match=r'\(S, T, 2\)'):
        render_paver_sample(
            dict(gt, action_centers=torch.zeros(S, T, 3)), None, GRID)


def test_render_with_predictions_and_numpy():
    gt = {k: v.numpy() for k, v in _gt().items()}
    pred = dict(
        risk_score=np.full((S, T), 0.5, np.float32),
        unknown_score=np.full((S, T), 0.5, np.float32),
        risk_logit=np.zeros((S, T), np.float32),
        unknown_logit=np.zeros((S, T), np.float32))
    img = render_paver_sample(gt, pred, GRID.to_dict(), dpi=40)
    # Half the dpi, five panels; the legend's one row (as at 80 dpi, where
    # the same 12.5 inches are 1000 px) 13 px high.
    assert img.shape == (224 + 13, 500, 3)
    with pytest.raises(ValueError, match=r'\(20, 20\).*\(40, 40\)'):
        render_paver_sample(gt, pred, BEVGrid(GRID.point_cloud_range,
                                              (40, 40)))


def _pred() -> dict:
    g = torch.Generator().manual_seed(1)
    return dict(
        risk_score=torch.rand(S, T, generator=g),
        unknown_score=torch.rand(S, T, generator=g))


def test_legend_strip_under_unchanged_panels():
    """The legend strip names every colour; the panels above it are the
    pixels of the picture without it."""
    from projects.paver.visualization import legend_entries
    assert [h.get_label() for h in legend_entries()] == [
        'Unknown (grey)', 'Free (white)', 'Occupied (black)',
        'action corridor (cyan)', 'rollouts (blue)', 'ego (orange)'
    ]
    gt = _gt()
    corridor_patch = np.array([255, 255, 255]) * 0.55 + np.array([0, 191, 217
                                                                  ]) * 0.45
    for pred, shape in ((None, TARGETS_ONLY_SHAPE), (_pred(), FULL_SHAPE)):
        img = render_paver_sample(gt, pred, GRID)
        bare = render_paver_sample(gt, pred, GRID, legend=False)
        assert img.shape == shape and bare.shape == (
            PANELS_HEIGHT, ) + shape[1:]
        np.testing.assert_array_equal(img[:PANELS_HEIGHT], bare)
        strip = img[PANELS_HEIGHT:]
        # Patches: Unknown grey, Occupied black, the corridor's cyan tint.
        for rgb in ((154, 154, 154), (17, 17, 17), corridor_patch):
            assert _count(strip, rgb, 6) >= 40, rgb
        # Lines and markers: rollouts blue, ego orange, the entry marker,
        # the invalid entry's grey cross.
        for rgb in ((48, 96, 255), (255, 165, 0), (204, 71, 120), (128, 128,
                                                                   128)):
            assert _count(strip, rgb, 12) >= 4, rgb
        assert _count(strip, (0, 0, 0), 60) >= 200  # the labels' text
