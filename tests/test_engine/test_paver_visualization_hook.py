"""PaverVisualizationHook with a fake runner around a reduced-size real
PaverPretrainDetector: when it draws, where it goes (work dir,
LocalVisBackend, TensorBoard), and that training state is kept. The
picture's content: tests/test_visualization/test_paver_sample_renderer.py."""
import copy
import glob
import os.path as osp
import types
from unittest import mock

import cv2
import numpy as np
import pytest
import torch
from mmengine.config import Config
from mmengine.structures import BaseDataElement
from mmengine.visualization import Visualizer

from mmdet3d.registry import HOOKS, MODELS
from mmdet3d.structures import Det3DDataSample
from mmdet3d.utils import register_all_modules
from projects.paver.engine import PaverVisualizationHook
from projects.paver.structures import NOMINAL_LIDAR2EGO, BEVGrid

register_all_modules(init_default_scope=True)
import projects.paver.models  # noqa: E402,F401

PROJECT_ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY_CFG = osp.join(PROJECT_ROOT, 'configs', 'paver', '_base_', 'models',
                    'paver_vad-tiny.py')
IMG_HW, BEV, S, T = (64, 96), 20, 4, 3
# VAD-Tiny's range at BEV x BEV cells.
GRID = BEVGrid(
    BEVGrid.from_config(Config.fromfile(TINY_CFG)).point_cloud_range,
    (BEV, BEV))
# Rendered size: 2.5 in per panel x 5.6 in at 80 dpi, and the legend strip
# under it (1 row of entries at 1000 px, 2 at 600 px).
FULL_SHAPE, TARGETS_ONLY_SHAPE = (475, 1000, 3), (491, 600, 3)


@pytest.fixture(scope='module')
def model():
    """VAD-Tiny's model at test size: ResNet-18, BEV 20 x 20, 2 layers."""
    cfg = copy.deepcopy(Config.fromfile(TINY_CFG).model.to_dict())
    cfg['img_backbone'].update(depth=18)
    cfg['img_neck'].update(in_channels=[512])
    head = cfg['pts_bbox_head']
    head['bev_grid'] = GRID.to_dict()
    # The encoder fills these from its grid.
    for key in ('row_num_embed', 'col_num_embed'):
        head['positional_encoding'].pop(key, None)
    head['transformer']['encoder'].pop('pc_range', None)
    head['transformer']['encoder']['num_layers'] = 2
    cfg['paver_head']['bev_grid'] = GRID.to_dict()
    torch.manual_seed(0)
    net = MODELS.build(cfg)
    net.init_weights()
    return net


def _rig() -> list:
    """lidar2img of six pinhole cameras at the LiDAR origin, VAD order."""
    h, w = IMG_HW
    f = (w / 2) / np.tan(np.deg2rad(35.0))
    k = np.array([[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0],
                  [0, 0, 0, 1]])
    mats = []
    for yaw in np.deg2rad((90., 35., 145., 270., 215., 325.)):
        l2c = np.eye(4)
        l2c[:3, :3] = [[np.sin(yaw), -np.cos(yaw), 0], [0, 0, -1],
                       [np.cos(yaw), np.sin(yaw), 0]]
        mats.append(k @ l2c)
    return mats


def _sample(seed: int, occupied: bool = True) -> Det3DDataSample:
    g = torch.Generator().manual_seed(seed)
    l2e = NOMINAL_LIDAR2EGO.copy()
    ds = Det3DDataSample(
        metainfo=dict(
            lidar2img=_rig(),
            img_shape=[IMG_HW] * 6,
            can_bus=np.zeros(18),
            lidar2ego=l2e,
            token=f'tok{seed}'))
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
    ds.gt_paver = BaseDataElement(
        action_states=torch.randn(S, T, 4, generator=g),
        action_centers=centers,
        action_headings=torch.full((S, T), np.pi / 2),
        risk_target=torch.rand(S, T, generator=g),
        unknown_target=torch.rand(S, T, generator=g),
        target_valid=torch.rand(S, T, generator=g) > 0.2,
        corridor_mask=corridor,
        evidence_map=evidence)
    return ds


def _batch(bs: int = 2) -> dict:
    g = torch.Generator().manual_seed(1)
    imgs = [
        torch.randint(0, 256, (6, 3, *IMG_HW), dtype=torch.uint8, generator=g)
        for _ in range(bs)
    ]
    return dict(
        inputs=dict(img=imgs), data_samples=[_sample(i) for i in range(bs)])


def _runner(model,
            tmp_path,
            it: int,
            backends=(dict(type='LocalVisBackend'), )):
    vis = Visualizer(
        name=f'paver_vis_test_{tmp_path.name}_{it}',
        vis_backends=list(backends),
        save_dir=str(tmp_path / 'vis'))
    return types.SimpleNamespace(
        model=model, work_dir=str(tmp_path), iter=it, visualizer=vis)


def test_train_iteration_picture_and_model_state(model, tmp_path):
    hook = HOOKS.build(
        dict(
            type='PaverVisualizationHook',
            bev_grid=GRID.to_dict(),
            interval=10,
            sample_index=1))
    batch = _batch()
    model.train()
    params = {k: v.clone() for k, v in model.state_dict().items()}
    # mmdet's ResNet keeps its norms in eval mode (norm_eval): compare modes.
    modes = [m.training for m in model.modules()]
    # runner.iter 8 -> iteration 9: nothing; runner.iter 9 -> iteration 10.
    runner = _runner(model, tmp_path, 8)
    with mock.patch.object(
            runner.visualizer, 'add_image',
            wraps=runner.visualizer.add_image) as add:
        hook.after_train_iter(runner, 0, batch)
        assert add.call_count == 0
        runner.iter = 9
        hook.after_train_iter(runner, 0, batch)
    assert add.call_count == 1
    (name, image), kwargs = add.call_args
    assert name == 'paver_train' and kwargs == dict(step=10)
    assert image.shape == FULL_SHAPE and image.dtype == np.uint8
    png = cv2.imread(str(tmp_path / 'paver_vis' / 'train_iter_0000010.png'))
    np.testing.assert_array_equal(png[..., ::-1], image)  # written as RGB
    local = cv2.imread(
        str(tmp_path / 'vis' / 'vis_data' / 'vis_image' /
            'paver_train_10.png'))
    np.testing.assert_array_equal(local,
                                  png)  # LocalVisBackend got the same picture
    # Training state untouched: mode, parameters, buffers, no gradients, and
    # no prediction written into the training batch.
    assert model.training and [m.training for m in model.modules()] == modes
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, params[k], rtol=0, atol=0, msg=k)
    assert all(p.grad is None for p in model.parameters())
    assert all('pred_paver' not in s for s in batch['data_samples'])


def test_grid_from_the_model(model, tmp_path):
    """Without ``bev_grid`` the hook draws on the model's grid, also through
    a model wrapper; a given grid is kept."""
    for runner_model in (model, types.SimpleNamespace(module=model)):
        hook = PaverVisualizationHook(interval=1, with_predictions=False)
        assert hook.bev_grid is None
        with mock.patch(
                'projects.paver.engine.hooks.paver_visualization_hook.'
                'is_model_wrapper', lambda m: m is not model):
            hook.before_run(types.SimpleNamespace(model=runner_model))
        assert hook.bev_grid == GRID == model.bev_grid
    other = BEVGrid(GRID.point_cloud_range, (10, 10))
    hook = PaverVisualizationHook(other, interval=1)
    hook.before_run(types.SimpleNamespace(model=model))
    assert hook.bev_grid == other
    runner = _runner(model, tmp_path, 0)
    hook = PaverVisualizationHook(interval=1, with_predictions=False)
    hook.before_run(runner)
    hook.after_train_iter(runner, 0, _batch(1))
    assert osp.isfile(tmp_path / 'paver_vis' / 'train_iter_0000001.png')


def test_predictions_are_the_models(model, tmp_path):
    hook = PaverVisualizationHook(GRID, interval=1)
    batch = _batch()
    pred = hook._predict(types.SimpleNamespace(model=model), batch, 1)
    model.eval()
    with torch.no_grad():
        direct = model.test_step(
            dict(
                inputs=dict(img=batch['inputs']['img'][1:]),
                data_samples=[copy.deepcopy(batch['data_samples'][1])]))
    model.train()
    assert pred.risk_score.shape == (S, T)
    torch.testing.assert_close(pred.risk_logit,
                               direct[0].pred_paver.risk_logit)
    torch.testing.assert_close(pred.unknown_score,
                               direct[0].pred_paver.unknown_score)


def test_val_pictures_from_the_outputs(model, tmp_path):
    hook = PaverVisualizationHook(
        GRID, interval=0, val_interval=2, max_val_images=1)
    runner = _runner(model, tmp_path, 30)
    outputs = [_sample(3)]
    outputs[0].pred_paver = BaseDataElement(
        risk_score=torch.full((S, T), 0.5),
        unknown_score=torch.full((S, T), 0.5),
        risk_logit=torch.zeros(S, T),
        unknown_logit=torch.zeros(S, T))
    with mock.patch.object(runner.visualizer, 'add_image') as add:
        hook.after_train_iter(runner, 0,
                              _batch())  # interval 0: never in training
        hook.before_val_epoch(runner)
        for batch_idx in range(
                5):  # batches 0, 2, 4 qualify; one picture per run
            hook.after_val_iter(runner, batch_idx, None, outputs)
        hook.before_val_epoch(runner)
        hook.after_val_iter(runner, 2, None, outputs)
    assert [c.args[0] for c in add.call_args_list
            ] == ['paver_val_batch0', 'paver_val_batch2']
    assert all(c.kwargs == dict(step=30) for c in add.call_args_list)
    files = sorted(glob.glob(str(tmp_path / 'paver_vis' / 'val_*.png')))
    assert [osp.basename(f) for f in files] == [
        'val_iter_0000030_batch_00000.png', 'val_iter_0000030_batch_00002.png'
    ]
    assert cv2.imread(files[0]).shape == FULL_SHAPE
    # Predictions without logits and a sample without them: fewer titles, no
    # crash.
    del outputs[0].pred_paver
    hook.before_test_epoch(runner)
    with mock.patch.object(runner.visualizer, 'add_image') as add:
        hook.after_test_iter(runner, 0, None, outputs)
    assert add.call_args.args[1].shape == TARGETS_ONLY_SHAPE


def test_tensorboard_backend(model, tmp_path):
    pytest.importorskip('tensorboard')
    hook = PaverVisualizationHook(
        GRID, interval=1, with_predictions=False, out_dir=None)
    runner = _runner(model, tmp_path, 0,
                     (dict(type='TensorboardVisBackend'), ))
    hook.after_train_iter(runner, 0, _batch(1))
    runner.visualizer.close()
    events = glob.glob(
        str(tmp_path / 'vis' / '**' / 'events.out.tfevents.*'), recursive=True)
    assert events and osp.getsize(events[0]) > 10000  # the PNG is inside
    assert not osp.exists(
        tmp_path / 'paver_vis')  # out_dir=None: backends only


def test_bad_input():
    with pytest.raises(ValueError, match='interval'):
        PaverVisualizationHook(GRID, interval=-1)
    with pytest.raises(ValueError, match='point_cloud_range'):
        PaverVisualizationHook(dict(point_cloud_range=(0, 1), bev_hw=(2, 2)))
    # No grid given and none on the model: named when the run starts.
    with pytest.raises(ValueError, match='no bev_grid.*Module'):
        PaverVisualizationHook(interval=1).before_run(
            types.SimpleNamespace(model=torch.nn.Module()))
    hook = PaverVisualizationHook(GRID, interval=1, with_predictions=False)
    batch = _batch(1)
    del batch['data_samples'][0].gt_paver
    runner = types.SimpleNamespace(
        iter=0, work_dir='.', visualizer=None, model=None)
    with pytest.raises(KeyError, match='training data sample.*gt_paver'):
        hook.after_train_iter(runner, 0, batch)
    # Maps on another grid than the hook's: named, not drawn stretched.
    other = PaverVisualizationHook(
        BEVGrid(GRID.point_cloud_range, (10, 10)),
        interval=1,
        with_predictions=False)
    with pytest.raises(ValueError, match=r'\(20, 20\).*\(10, 10\)'):
        other.after_train_iter(runner, 0, _batch(1))
