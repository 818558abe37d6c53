"""The analysis tools' model plumbing on a reduced PAVER model: checkpoint
checks, BEV extraction, and the correct-input row against ``predict``."""
import copy
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine import Config
from mmengine.structures import BaseDataElement

from mmdet3d.structures import Det3DDataSample
from projects.paver.evaluation.frozen_controls import (InterventionAccumulator,
                                                       run_controls)
from projects.paver.evaluation.frozen_runner import (build_frozen_model,
                                                     forward_bev, stack_gt)
from projects.paver.evaluation.interventions import make_cell_permutation
from projects.paver.evaluation.stats import bce_with_logits

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
IMG_HW, BEV, S, T = (64, 96), 20, 3, 4


@pytest.fixture(scope='module')
def cfg() -> Config:
    import projects.paver  # noqa: F401  (registers the modules)
    from mmengine.registry import init_default_scope
    init_default_scope('mmdet3d')
    model = copy.deepcopy(Config.fromfile(osp.join(
        ROOT, 'configs', 'paver', '_base_', 'models',
        'paver_vad-tiny.py')).model.to_dict())
    model['img_backbone'].update(depth=18)
    model['img_neck'].update(in_channels=[512])
    head = model['pts_bbox_head']
    head.update(bev_h=BEV, bev_w=BEV)
    head['positional_encoding'].update(row_num_embed=BEV, col_num_embed=BEV)
    head['transformer']['encoder']['num_layers'] = 1
    return Config(dict(model=model))


def _batch(num: int, seed: int = 0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    # Forward-looking pinhole cameras; the exact rig does not matter here.
    cam = np.array([[40., 0, 48, 0], [0, 40., 32, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    lidar2cam = np.array([[1., 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    samples = []
    for i in range(num):
        ds = Det3DDataSample(metainfo=dict(
            lidar2img=[cam @ lidar2cam] * 6, img_shape=[IMG_HW] * 6,
            can_bus=np.zeros(18), token=f't{i}', scene_token=f's{i % 2}'))
        valid = torch.rand(S, T, generator=gen) > 0.2
        ds.gt_paver = BaseDataElement(
            states=torch.randn(S, T, 4, generator=gen),
            centers=(torch.rand(S, T, 2, generator=gen) - 0.5) * 20,
            risk=torch.rand(S, T, generator=gen),
            unknown=torch.rand(S, T, generator=gen), valid=valid,
            corridor_mask=torch.rand(BEV, BEV, generator=gen) > 0.9,
            evidence_map=torch.randint(0, 3, (BEV, BEV), generator=gen,
                                       dtype=torch.uint8))
        samples.append(ds)
    imgs = [torch.randint(0, 256, (6, 3, *IMG_HW), generator=gen,
                          dtype=torch.uint8) for _ in range(num)]
    return dict(inputs=dict(img=imgs), data_samples=samples)


def test_checkpoint_checks(cfg, tmp_path):
    model = build_frozen_model(cfg, 'random', seed=0)
    assert not model.training
    assert not any(p.requires_grad for p in model.parameters())
    again = build_frozen_model(cfg, 'random', seed=0)
    torch.testing.assert_close(model.paver_head.mask_token,
                               again.paver_head.mask_token)
    state = model.state_dict()
    full = str(tmp_path / 'full.pth')
    torch.save(dict(state_dict=state), full)
    loaded = build_frozen_model(cfg, full, seed=1,
                                require_prefixes=('paver_head.', ))
    torch.testing.assert_close(loaded.paver_head.mask_token,
                               model.paver_head.mask_token)
    encoder_only = str(tmp_path / 'encoder.pth')
    torch.save(dict(state_dict={k: v for k, v in state.items()
                                if not k.startswith('paver_head.')}),
               encoder_only)
    with pytest.raises(KeyError, match='paver_head'):
        build_frozen_model(cfg, encoder_only,
                           require_prefixes=('paver_head.', ))
    with pytest.raises(FileNotFoundError, match='nope.pth'):
        build_frozen_model(cfg, str(tmp_path / 'nope.pth'))


def test_correct_row_equals_predict(cfg):
    model = build_frozen_model(cfg, 'random', seed=0)
    batch = _batch(3)
    bev, samples = forward_bev(model, batch)
    assert bev.shape == (3, 256, BEV, BEV)
    gt = stack_gt(samples, bev.device)
    assert gt['valid'].dtype == torch.bool and gt['centers'].shape == (3, S, T, 2)
    acc = InterventionAccumulator()
    tokens = [s.metainfo['token'] for s in samples]
    scenes = [s.metainfo['scene_token'] for s in samples]
    run_controls([(bev, gt, scenes, tokens, [0, 1, 2])], model.paver_head, acc,
                 make_cell_permutation(BEV, BEV))
    with torch.no_grad():
        data = model.data_preprocessor(_batch(3), False)
        preds = model(**data, mode='predict')
    valid = torch.stack([p.pred_paver.valid for p in preds])
    logit = torch.stack([p.pred_paver.risk_logit for p in preds])
    target = torch.stack([p.pred_paver.risk_target for p in preds])
    expected = bce_with_logits(logit[valid].numpy(), target[valid].numpy())
    summary = acc.summarize(num_bootstrap=50)
    assert summary['correct']['risk']['mean'] == pytest.approx(
        expected.mean(), rel=1e-5)
    assert summary['correct']['num_valid'] == int(valid.sum())
    # A randomly initialised encoder still reacts to every intervention.
    for name in ('cross_scene', 'zero_context', 'spatial_permutation',
                 'action_permutation'):
        assert summary[name]['risk']['delta'] != 0.0, name
    with pytest.raises(KeyError, match='gt_paver.evidence_map'):
        stack_gt([Det3DDataSample(gt_paver=BaseDataElement())], bev.device,
                 keys=('evidence_map', ))
