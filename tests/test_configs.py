"""Every config in configs/paver/ parses and its model builds."""
import glob
import os.path as osp

import pytest
from mmengine.config import Config

from mmdet3d.registry import MODELS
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
    expected = next((n for k, n in HEAD_PARAMS.items() if f'-{k}_' in name), 10258)
    if 'noactionstate' in name:
        expected -= 4 * 256  # the first layer loses its (x, y, psi, v) inputs
    assert head_params == expected
    grid = (100, 100) if 'vad-tiny' in name else (200, 200)
    assert model.pts_bbox_head.bev_embedding.weight.shape == (grid[0] * grid[1], 256)
    pipeline = cfg.train_dataloader.dataset.pipeline
    evidence = next(t for t in pipeline if t['type'] == 'LidarEvidenceTransform')
    assert tuple(evidence['bev_hw']) == grid
    scale = next(t for t in pipeline if t['type'] == 'PaverMultiViewScalePad')['scale']
    assert scale == (0.4 if 'vad-tiny' in name else 0.8)
    assert model.paver_head.use_mask == ('nomask' not in name)
    assert model.paver_head.use_action_state == ('noactionstate' not in name)
