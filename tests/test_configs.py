"""Every config in configs/paver/ parses and its model builds."""
import glob
import os.path as osp

import pytest
from mmengine.config import Config

from mmdet3d.registry import MODELS
from projects.paver.structures import BEVGrid
from tests.conftest import PROJECT_ROOT

CONFIGS = sorted(glob.glob(osp.join(PROJECT_ROOT, 'configs', 'paver', '*.py')))
# Spec section 5: PAVER head sizes.
HEAD_PARAMS = {'30k': 28450, '90k': 93986}


def test_configs_found():
    assert len(CONFIGS) >= 7


@pytest.mark.parametrize('path', CONFIGS, ids=osp.basename)
def test_config_builds(path):
    cfg = Config.fromfile(path)
    assert cfg.default_scope == 'mmdet3d'
    assert cfg.custom_imports['imports'] == [
        'projects.paver.datasets', 'projects.paver.models',
        'projects.paver.evaluation', 'projects.paver.engine'
    ]
    model = MODELS.build(cfg.model)
    name = osp.basename(path)
    head_params = sum(p.numel() for p in model.paver_head.parameters())
    expected = next((n for k, n in HEAD_PARAMS.items() if f'-{k}_' in name),
                    10258)
    if 'noactionstate' in name:
        expected -= 4 * 256  # the first layer loses its (x, y, psi, v) inputs
    assert head_params == expected
    tiny = 'vad-tiny' in name or 'genad' in name  # GenAD: Tiny's encoder
    uniad = 'uniad-tiny' in name  # Bench2DriveZoo's UniAD-Tiny: 100 x 100
    grid = (100, 100) if tiny or uniad else (200, 200)
    assert model.pts_bbox_head.bev_embedding.weight.shape == (grid[0] *
                                                              grid[1], 256)
    pipeline = cfg.train_dataloader.dataset.pipeline
    evidence = next(t for t in pipeline
                    if t['type'] == 'LidarEvidenceTransform')
    assert tuple(evidence['bev_grid']['bev_hw']) == grid
    scale = next(t for t in pipeline
                 if t['type'] == 'PaverMultiViewScalePad')['scale']
    # The Bench2Drive demo's one reduction: images scaled 0.25 on CPU.
    full = 0.25 if name.endswith('_b2d-demo.py') else 1.0
    assert scale == (full if uniad else 0.4 if tiny else 0.8)
    b2d = name.endswith('_b2d.py') or name.endswith('_b2d-demo.py')
    assert cfg.train_dataloader.dataset.type == ('PaverB2DDataset' if b2d else
                                                 'PaverNuScenesDataset')
    assert list(cfg.bev_grid.point_cloud_range) == ([
        -51.2, -51.2, -5.0, 51.2, 51.2, 3.0
    ] if uniad else [-15.0, -30.0, -2.0, 15.0, 30.0, 2.0])
    if uniad or b2d:  # UniAD-Tiny's and VAD-B2D's 4 levels and 3 / 6 layers
        layers = model.pts_bbox_head.transformer.encoder.layers
        assert model.img_neck.num_outs == 4
        assert len(layers) == (3 if uniad else 6)
    assert model.paver_head.use_mask == ('nomask' not in name)
    assert model.paver_head.use_action_state == ('noactionstate' not in name)


def _grid_users(cfg: Config) -> list:
    """``(where, bev_grid)`` of every data step and hook that takes a grid."""
    users = []
    for split in ('train', 'val', 'test'):
        for i, step in enumerate(cfg[f'{split}_dataloader'].dataset.pipeline):
            if 'bev_grid' in step:
                users.append(
                    (f'{split} pipeline[{i}] {step.type}', step.bev_grid))
    for i, hook in enumerate(cfg.get('custom_hooks', [])):
        if 'bev_grid' in hook:
            users.append((f'custom_hooks[{i}] {hook.type}', hook.bev_grid))
    return users


@pytest.mark.parametrize('path', CONFIGS, ids=osp.basename)
def test_every_step_reads_the_one_grid(path):
    """The grid is stated once (the model _base_'s ``bev_grid``): the
    encoder, the PAVER head, the evidence and target steps of every split
    and the visualisation hook all hold that grid; no data step or hook is
    left with the dataset _base_'s None placeholders."""
    cfg = Config.fromfile(path)
    model = MODELS.build(cfg.model)
    grid = model.pts_bbox_head.bev_grid
    assert BEVGrid.build(cfg.bev_grid) == grid
    assert model.paver_head.bev_grid == grid
    users = _grid_users(cfg)
    types = {where.split()[-1] for where, _ in users}
    assert {
        'LidarEvidenceTransform', 'PaverActionTargets',
        'PaverVisualizationHook'
    } <= types
    for where, value in users:
        grid.check_equal(value, 'the model', where)
    for split in ('train', 'val', 'test'):
        for step in cfg[f'{split}_dataloader'].dataset.pipeline:
            assert None not in step.values(), (split, step)
    for hook in cfg.custom_hooks:
        assert None not in hook.values(), hook


def test_base_is_a_delta_with_the_same_pipeline():
    """VAD-Base changes grid and scale, not the pipeline's steps; the
    pseudo-LiDAR config changes only the points source."""

    def steps(name, split='train'):
        cfg = Config.fromfile(osp.join(PROJECT_ROOT, 'configs', 'paver', name))
        return [s.type for s in cfg[f'{split}_dataloader'].dataset.pipeline]

    tiny = steps('paver_vad-tiny_4xb4-cosine-20e_nus.py')
    assert steps('paver_vad-base_4xb4-cosine-20e_nus.py') == tiny
    pseudo = steps('paver_vad-tiny-pseudo-lidar_4xb4-cosine-20e_nus.py', 'val')
    assert pseudo == [
        'PaverPseudoLidarFromDepth' if t == 'PaverLoadPointsFromFile' else t
        for t in steps('paver_vad-tiny_4xb4-cosine-20e_nus.py', 'val')
    ]
