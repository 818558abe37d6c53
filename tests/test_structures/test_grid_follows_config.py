"""A non-default BEV grid set through one config value: 50 x 50 cells over
x in [-10, 10), y in [-20, 20) (0.4 m x 0.8 m). The configs are copied and
only the ``bev_grid`` statement of the model _base_ is replaced; then the
encoder, the PAVER head, the evidence map and the targets (the steps the
datasets build) and the picture hook (on the model) built from that config
all work on the new grid."""
import os.path as osp
import re
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from mmengine.config import Config

import projects.paver.datasets  # noqa: F401  (registers the transforms)
import projects.paver.engine  # noqa: F401  (registers the hook)
import projects.paver.models  # noqa: F401  (registers the model)
from mmdet3d.registry import DATASETS, HOOKS, MODELS
from projects.paver.structures import (FREE, NOMINAL_LIDAR2EGO, OCCUPIED,
                                       BEVGrid)
from tests.conftest import PROJECT_ROOT

GRID = BEVGrid((-10., -20., -2., 10., 20., 2.), (50, 50))
EXPERIMENT = 'paver_vad-tiny_4xb4-cosine-20e_nus.py'
MODEL_BASE = osp.join('_base_', 'models', 'paver_vad-tiny.py')
# An obstacle at x = 6.1, y = -13.3 m: cell (row 8, col 40) of GRID
# (6.7 / 0.8 = 8.4, 16.1 / 0.4 = 40.25); (27, 70) on VAD-Tiny's grid.
OBSTACLE_XY = (6.1, -13.3)
OBSTACLE_CELL = (8, 40)


@pytest.fixture(scope='module')
def cfg(tmp_path_factory) -> Config:
    """The VAD-Tiny experiment with only ``bev_grid`` changed."""
    root = tmp_path_factory.mktemp('configs') / 'paver'
    shutil.copytree(osp.join(PROJECT_ROOT, 'configs', 'paver'), root)
    path = root / MODEL_BASE
    text = path.read_text()
    statement = re.compile(r'^bev_grid = .*$', re.M)
    assert len(statement.findall(text)) == 1, 'the grid is stated once'
    new = (f'bev_grid = dict(point_cloud_range='
           f'{list(GRID.point_cloud_range)}, bev_hw={GRID.bev_hw})')
    path.write_text(statement.sub(new, text))
    return Config.fromfile(str(root / EXPERIMENT))


@pytest.fixture(scope='module')
def model(cfg):
    return MODELS.build(cfg.model)


def _step(cfg: Config, name: str, split: str = 'train'):
    """The ``name`` step as the split's dataset builds it (no info file is
    read)."""
    dataset = DATASETS.build(
        dict(cfg[f'{split}_dataloader'].dataset, lazy_init=True))
    return next(
        t for t in dataset.pipeline.transforms if type(t).__name__ == name)


def _sweep() -> np.ndarray:
    """Flat ground every 0.2 m at LiDAR z = -1.84 m over the whole grid and
    a 1 m tall post at ``OBSTACLE_XY``: (N, 5) float32."""
    xs = np.arange(GRID.x_min + 0.1, GRID.x_max, 0.2)
    ys = np.arange(GRID.y_min + 0.1, GRID.y_max, 0.2)
    gx, gy = np.meshgrid(xs, ys)
    ground = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.84)], 1)
    post = np.array([(*OBSTACLE_XY, z) for z in np.linspace(-1.3, -0.3, 6)])
    pts = np.zeros((len(ground) + len(post), 5), np.float32)
    pts[:, :3] = np.concatenate([ground, post])
    return pts


def test_model_follows_the_grid(cfg, model):
    assert BEVGrid.build(cfg.bev_grid) == GRID
    assert model.bev_grid == GRID and model.paver_head.bev_grid == GRID
    encoder = model.pts_bbox_head
    assert encoder.bev_embedding.weight.shape == (50 * 50, 256)
    assert encoder.positional_encoding.row_embed.weight.shape[0] == 50
    assert encoder.positional_encoding.col_embed.weight.shape[0] == 50
    assert tuple(encoder.transformer.encoder.pc_range) == \
        GRID.point_cloud_range


def test_evidence_map_and_targets_follow_the_grid(cfg):
    evidence = _step(cfg, 'LidarEvidenceTransform')
    sampler = _step(cfg, 'ActionSampler', split='val')  # no noise
    targets = _step(cfg, 'PaverActionTargets')
    results = evidence(
        dict(
            points=_sweep(),
            token='t',
            ego_speed=6.0,
            lidar2ego=NOMINAL_LIDAR2EGO.copy()))
    emap = results['evidence_map']
    assert emap.shape == (50, 50)
    assert BEVGrid.build(results['bev_grid']) == GRID
    assert {tuple(c) for c in np.argwhere(emap == OCCUPIED)} == {OBSTACLE_CELL}
    assert (emap[emap != OCCUPIED] == FREE).all()

    out = targets(sampler(dict(results)))
    assert out['corridor_mask'].shape == (50, 50)
    assert out['risk_target'].shape == out['target_valid'].shape == (12, 6)
    # The corridor is exactly the cells of the in-range queries on GRID.
    q = out['query_points'].astype(np.float64)
    col = np.floor((q[..., 0] - GRID.x_min) / 0.4)
    row = np.floor((q[..., 1] - GRID.y_min) / 0.8)
    inside = (col >= 0) & (col < 50) & (row >= 0) & (row < 50)
    expected = np.zeros((50, 50), bool)
    expected[row[inside].astype(int), col[inside].astype(int)] = True
    np.testing.assert_array_equal(out['corridor_mask'], expected)
    assert out['corridor_mask'].any() and not inside.all()

    # An action centred on the obstacle, heading +x: the five queries across
    # 1.73 m along y fall in rows 7, 7, 8, 8, 9 of column 40; two of them
    # in the occupied cell.
    one = targets(
        dict(
            evidence_map=emap,
            bev_grid=results['bev_grid'],
            action_centers=np.array([[OBSTACLE_XY]], np.float32),
            action_headings=np.zeros((1, 1), np.float32)))
    assert one['risk_target'][0, 0] == pytest.approx(2 / 5)
    assert one['unknown_target'][0, 0] == 0.0
    assert {tuple(c)
            for c in np.argwhere(one['corridor_mask'])} == {(7, 40), (8, 40),
                                                            (9, 40)}


def test_head_samples_the_grid(cfg):
    head = MODELS.build(cfg.model.paver_head)
    assert head.bev_grid == GRID
    # F holds each cell's index row * W + col: sampling at the obstacle
    # returns its cell.
    feats = torch.arange(
        GRID.num_cells, dtype=torch.float32).view(1, 1, 50, 50)
    grid = head.centers_to_grid(torch.tensor([[OBSTACLE_XY]]))
    x, y = GRID.cell_centers()
    centre = head.centers_to_grid(
        torch.tensor([[[x[OBSTACLE_CELL], y[OBSTACLE_CELL]]]],
                     dtype=torch.float32))
    for g in (grid, centre):
        z = F.grid_sample(
            feats, g.view(1, 1, 1, 2), mode='nearest', align_corners=False)
        assert z.item() == OBSTACLE_CELL[0] * 50 + OBSTACLE_CELL[1]
    # Forward runs on the grid's features and refuses VAD-Tiny's.
    centers = torch.zeros(1, 2, 3, 2)
    states = torch.zeros(1, 2, 3, 4)
    risk, _ = head(
        torch.randn(1, 256, 50, 50), centers, states,
        torch.zeros(1, 50, 50, dtype=torch.bool))
    assert risk.shape == (1, 2, 3)
    with pytest.raises(ValueError, match='grid'):
        head(
            torch.randn(1, 256, 100, 100), centers, states,
            torch.zeros(1, 100, 100, dtype=torch.bool))


def test_picture_follows_the_grid(cfg, model):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from projects.paver.visualization.bev_drawing import draw_evidence
    hooks = [h for h in cfg.custom_hooks if h.type == 'PaverVisualizationHook']
    assert len(hooks) == 1
    hook = HOOKS.build(hooks[0])
    hook.before_run(SimpleNamespace(model=model))
    assert hook.bev_grid == GRID
    # The hook's grid sets the drawn extent; a map of another grid is
    # refused, not drawn stretched.
    emap = _step(cfg, 'LidarEvidenceTransform')(
        dict(points=_sweep()))['evidence_map']
    fig, ax = plt.subplots()
    try:
        draw_evidence(ax, emap, None, hook.bev_grid)
        assert ax.get_xlim() == (-10.0, 10.0)
        assert ax.get_ylim() == (-20.0, 20.0)
        image = ax.get_images()[0]
        assert image.get_extent() == [-10.0, 10.0, -20.0, 20.0]
        assert image.get_array().shape == (50, 50)
        with pytest.raises(ValueError, match='evidence map'):
            draw_evidence(ax, np.zeros((100, 100), np.uint8), None,
                          hook.bev_grid)
    finally:
        plt.close(fig)
