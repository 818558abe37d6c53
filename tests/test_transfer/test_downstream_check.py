"""check_downstream on downstream config files written here in hustvl/VAD's
field layout (a ``_base_`` chain included): the matching pair passes, each
changed row is named, unreadable configs get a clear error."""
import os.path as osp

import pytest
import torch
from mmengine.config import Config

from projects.paver.transfer import export_encoder
from projects.paver.transfer.contract import (DownstreamConfigError,
                                              contract_from_mmcv1_config)
from projects.paver.transfer.downstream_check import (check_downstream,
                                                      format_downstream_check,
                                                      load_mmcv1_config)
from tests.conftest import run_tool
from tests.test_transfer._checkpoints import (encoder_state_dict,
                                              paver_checkpoint)
from tests.test_transfer.test_export import ROOT

RGB = dict(
    mean=[123.675, 116.28, 103.53], std=[58.395, 57.12, 57.375], to_rgb=True)
BGR = dict(mean=[103.53, 116.28, 123.675], std=[1.0, 1.0, 1.0], to_rgb=False)
TINY = dict(h=100, layers=3, levels=1, out=(3, ), in_ch=[2048], scale=0.4)
BASE = dict(
    h=200,
    layers=6,
    levels=4,
    out=(1, 2, 3),
    in_ch=[512, 1024, 2048],
    scale=0.8)
NUS_RANGE = [-15.0, -30.0, -2.0, 15.0, 30.0, 2.0]

# VAD's projects/configs/datasets/custom_nus-3d.py, abridged: the child
# config overrides its range and dataset type and merges into ``data``.
BASE_DATASET = """
point_cloud_range = [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0]
dataset_type = 'NuScenesDataset'
data = dict(samples_per_gpu=4, train=dict(type=dataset_type, ann_file='x'))
"""
BASE_RUNTIME = "checkpoint_config = dict(interval=1)\nlog_level = 'INFO'\n"
MODEL = """
_base_ = ['../datasets/custom_nus-3d.py', '../_base_/default_runtime.py']
plugin = True
point_cloud_range = {pc}
img_norm_cfg = dict(mean={mean}, std={std}, to_rgb={to_rgb})
_dim_ = 256
_ffn_dim_ = _dim_ * 2
_num_levels_ = {levels}
bev_h_ = {h}
bev_w_ = {h}
model = dict(
    type='VAD',
    img_backbone=dict(type='ResNet', depth=50, num_stages=4,
                      out_indices={out}, frozen_stages={frozen},
                      norm_cfg=dict(type='BN', requires_grad=False),
                      norm_eval=True, style='pytorch'),
    img_neck=dict(type='FPN', in_channels={in_ch}, out_channels=_dim_,
                  start_level=0, add_extra_convs='on_output',
                  num_outs=_num_levels_, relu_before_extra_convs=True),
    pts_bbox_head=dict(
        type='VADHead', bev_h=bev_h_, bev_w=bev_w_, in_channels=_dim_,
        transformer=dict(
            type='VADPerceptionTransformer', rotate_prev_bev=True,
            use_shift=True, use_can_bus=True, embed_dims=_dim_,
            encoder=dict(
                type='BEVFormerEncoder', num_layers={layers},
                pc_range=point_cloud_range, num_points_in_pillar=4,
                return_intermediate=False,
                transformerlayers=dict(
                    type='BEVFormerLayer',
                    attn_cfgs=[
                        dict(type='TemporalSelfAttention', embed_dims=_dim_,
                             num_levels=1),
                        dict(type='SpatialCrossAttention',
                             pc_range=point_cloud_range,
                             deformable_attention=dict(
                                 type='MSDeformableAttention3D',
                                 embed_dims=_dim_, num_points=8,
                                 num_levels=_num_levels_),
                             embed_dims=_dim_)],
                    feedforward_channels=_ffn_dim_, ffn_dropout=0.1,
                    operation_order=('self_attn', 'norm', 'cross_attn',
                                     'norm', 'ffn', 'norm'))))))
dataset_type = 'VADCustomNuScenesDataset'
train_pipeline = [
    dict(type='LoadMultiViewImageFromFiles', to_float32=True),
    dict(type='NormalizeMultiviewImage', **img_norm_cfg),
    dict(type='RandomScaleImageMultiViewImage', scales=[{scale}]),
    dict(type='PadMultiViewImage', size_divisor=32),
]
data = dict(train=dict(type=dataset_type, pipeline=train_pipeline{extra}))
"""


def write_config(root,
                 name='VAD_tiny_e2e.py',
                 size=TINY,
                 norm=RGB,
                 pc=NUS_RANGE,
                 frozen=1,
                 extra=''):
    """A VAD-layout config under ``root/projects/configs/VAD``."""
    files = {
        'projects/configs/datasets/custom_nus-3d.py':
        BASE_DATASET,
        'projects/configs/_base_/default_runtime.py':
        BASE_RUNTIME,
        f'projects/configs/VAD/{name}':
        MODEL.format(pc=pc, frozen=frozen, extra=extra, **norm, **size),
    }
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return str(root / f'projects/configs/VAD/{name}')


@pytest.fixture(scope='module')
def exports(tmp_path_factory):
    """Tiny exports pretrained (per their stored config) under ImageNet
    RGB and under BGR std 1."""
    d = tmp_path_factory.mktemp('exports')
    out = {}
    for name, config in (('rgb', 'paver_vad-tiny-rgb_4xb4-cosine-20e_nus.py'),
                         ('bgr', 'paver_vad-tiny_4xb4-cosine-20e_nus.py')):
        ckpt = paver_checkpoint(encoder_state_dict('vad-tiny'))
        ckpt['meta']['cfg'] = Config.fromfile(
            osp.join(ROOT, 'configs', 'paver', config)).pretty_text
        src = str(d / f'{name}_src.pth')
        torch.save(ckpt, src)
        out[name] = str(d / f'{name}.pth')
        export_encoder(src, out[name], 'vad-tiny', quiet=True)
    return out


def test_base_chain_is_resolved_like_mmcv(tmp_path):
    cfg = load_mmcv1_config(write_config(tmp_path))
    assert cfg['point_cloud_range'] == NUS_RANGE  # the child's wins
    assert cfg['data']['samples_per_gpu'] == 4  # merged from _base_
    assert cfg['data']['train']['type'] == 'VADCustomNuScenesDataset'
    assert cfg['data']['train']['ann_file'] == 'x'
    assert cfg['log_level'] == 'INFO' and '_base_' not in cfg


def test_top_level_train_pipeline_is_read_without_data_train_pipeline(
        tmp_path):
    """A config whose data.train has no pipeline gives the same input rows
    from its top-level train_pipeline."""
    cfg = load_mmcv1_config(write_config(tmp_path))
    full = contract_from_mmcv1_config(cfg)
    del cfg['data']['train']['pipeline']
    top = contract_from_mmcv1_config(cfg)
    for row in ('img_norm', 'img_scale', 'img_padded_size'):
        assert top[row] == full[row] is not None, row


def test_rows_a_vad_config_states_otherwise_or_leaves_out(tmp_path):
    """The transformer's own numbers where they differ from the defaults;
    without a RandomScaleImageMultiViewImage step full-size images, padded;
    a neck without add_extra_convs gets mmdet's FPN default, False."""
    cfg = load_mmcv1_config(write_config(tmp_path))
    assert contract_from_mmcv1_config(cfg)['fpn_add_extra_convs'] == \
        'on_output'
    transformer = cfg['model']['pts_bbox_head']['transformer']
    transformer['use_can_bus'] = False
    transformer['encoder']['num_points_in_pillar'] = 8
    transformer['encoder']['pc_range'] = [-20, -40, -3, 20, 40, 3]
    cfg['data']['train']['pipeline'] = [
        step for step in cfg['train_pipeline']
        if step['type'] != 'RandomScaleImageMultiViewImage'
    ]
    del cfg['model']['img_neck']['add_extra_convs']
    rows = contract_from_mmcv1_config(cfg)
    assert rows['use_can_bus'] is False
    assert rows['num_points_in_pillar'] == 8
    assert rows['point_cloud_range'] == [-20.0, -40.0, -3.0, 20.0, 40.0, 3.0]
    assert rows['img_scale'] == 1.0
    assert rows['img_padded_size'] == [1600, 928]
    assert rows['fpn_add_extra_convs'] is False
    # The neck's in_channels as stated (here not the ResNet stage's 2048),
    # else the backbone's.
    cfg['model']['img_neck']['in_channels'] = [1024]
    assert contract_from_mmcv1_config(cfg)['fpn_in_channels'] == [1024]
    del cfg['model']['img_neck']['in_channels']
    assert contract_from_mmcv1_config(cfg)['fpn_in_channels'] == [2048]
    # NormalizeMultiviewImage without to_rgb: its default, True.
    norm, = [
        s for s in cfg['data']['train']['pipeline']
        if s['type'] == 'NormalizeMultiviewImage'
    ]
    norm.pop('to_rgb', None)
    assert contract_from_mmcv1_config(cfg)['img_norm']['to_rgb'] is True
    norm['to_rgb'] = False
    assert contract_from_mmcv1_config(cfg)['img_norm']['to_rgb'] is False
    # A std without a mean is no normalisation (nor is a top-level
    # img_norm_cfg read then).
    del norm['mean']
    cfg.pop('img_norm_cfg', None)
    assert contract_from_mmcv1_config(cfg)['img_norm'] is None
    # Several scales (a random pick per sample): no one input size, the
    # rows stay unknown.
    cfg['data']['train']['pipeline'].insert(
        0, dict(type='RandomScaleImageMultiViewImage', scales=[0.5, 0.8]))
    rows = contract_from_mmcv1_config(cfg)
    assert (rows['img_scale'], rows['img_padded_size']) == (None, None)
    del cfg['data']['train']['pipeline'][0]
    # VAD's PerceptionTransformer and BEVFormerEncoder defaults: CAN bus
    # on, 4 points per pillar.
    del transformer['use_can_bus'], transformer['encoder'][
        'num_points_in_pillar']
    rows = contract_from_mmcv1_config(cfg)
    assert (rows['use_can_bus'], rows['num_points_in_pillar']) == (True, 4)


def test_matching_pair_exits_0(exports, tmp_path):
    config = write_config(tmp_path)
    run = run_tool('check_downstream', exports['rgb'], config)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'all 411 encoder tensors fit (vad-tiny)' in run.stdout
    assert 'the export fits this config' in run.stdout
    assert 'MISMATCH' not in run.stdout


@pytest.mark.parametrize(
    'export, kwargs, rows', [
        ('rgb', dict(size=BASE, name='VAD_base_e2e.py'), [
            'bev_h', 'bev_w', 'num_layers', 'num_levels',
            'backbone_out_indices', 'fpn_in_channels', 'fpn_num_outs',
            'img_scale', 'img_padded_size'
        ]),
        ('bgr', dict(), ['img_norm']),
        ('rgb', dict(pc=[-51.2, -51.2, -5.0, 51.2, 51.2, 3.0]),
         ['point_cloud_range']),
        ('rgb',
         dict(extra=", camera_order=['CAM_FRONT', 'CAM_FRONT_LEFT', "
              "'CAM_FRONT_RIGHT', 'CAM_BACK', 'CAM_BACK_LEFT', "
              "'CAM_BACK_RIGHT']"), ['camera_order']),
    ],
    ids=['tiny-vs-base', 'bgr-vs-rgb', 'range-102m', 'camera-order'])
def test_each_changed_row_is_named(export, kwargs, rows, exports, tmp_path):
    config = write_config(tmp_path, **kwargs)
    result = check_downstream(exports[export], config)
    assert not result['ok']
    assert result['mismatched'] == rows and result['unknown'] == []
    text = format_downstream_check(exports[export], config, result)
    for row in rows:
        assert f'MISMATCH  : {row} (changes the transferred numbers)' in text
    assert text.endswith('does NOT fit')
    if kwargs.get('size') is BASE:  # the keys do not fit either
        assert 'pts_bbox_head.bev_embedding.weight: shape [10000, 256], ' \
            'expected [40000, 256]' in text


def test_cli_exit_1_names_the_row(exports, tmp_path):
    config = write_config(tmp_path)
    run = run_tool('check_downstream', exports['bgr'], config)
    assert run.returncode == 1
    assert 'MISMATCH  : img_norm' in run.stdout


def test_rows_that_keep_the_numbers_only_warn(exports, tmp_path):
    config = write_config(tmp_path, frozen=4)  # e.g. UniAD's frozen backbone
    result = check_downstream(exports['rgb'], config)
    assert result['ok'] and result['warnings'] == ['frozen_stages']
    assert 'warning   : frozen_stages differs' in format_downstream_check(
        exports['rgb'], config, result)


def test_unreadable_configs_get_a_clear_error(exports, tmp_path):
    no_model = tmp_path / 'no_model.py'
    no_model.write_text("optimizer = dict(type='AdamW')\n")
    with pytest.raises(
            DownstreamConfigError, match=r'no_model.py: no model dict'):
        check_downstream(exports['rgb'], str(no_model))
    # The message names the config's first 12 top-level names, sorted.
    names = [f'name_{i:02d}' for i in range(14)]
    with pytest.raises(DownstreamConfigError) as no_model_dict:
        contract_from_mmcv1_config(dict.fromkeys(names[::-1], 0), 'c.py')
    assert str(no_model_dict.value).endswith(f'top-level names: {names[:12]}')
    # A model whose encoder numbers are of the wrong type: named, not a
    # traceback.
    odd = dict(
        model=dict(
            pts_bbox_head=dict(
                bev_h=[100], bev_w=100, transformer=dict(encoder={}))))
    with pytest.raises(
            DownstreamConfigError,
            match=r'c.py: the model has no BEV encoder this tool reads .*'
            r'TypeError: int\(\) argument'):
        contract_from_mmcv1_config(odd, 'c.py')
    odd['model']['pts_bbox_head']['bev_h'] = 'a hundred'
    with pytest.raises(DownstreamConfigError, match='ValueError: invalid'):
        contract_from_mmcv1_config(odd, 'c.py')
    with pytest.raises(
            DownstreamConfigError, match='KeyError: .*has no pts_bbox_head'):
        contract_from_mmcv1_config(dict(model=dict(type='VAD')), 'c.py')
    broken = tmp_path / 'broken.py'
    broken.write_text('model = dict(\n  type="VAD",\n')
    with pytest.raises(
            DownstreamConfigError,
            match=r'broken.py: not valid Python \(line \d+'):
        check_downstream(exports['rgb'], str(broken))
    missing_base = tmp_path / 'missing_base.py'
    missing_base.write_text("_base_ = ['./nope.py']\nmodel = dict()\n")
    with pytest.raises(FileNotFoundError, match='nope.py'):
        check_downstream(exports['rgb'], str(missing_base))
    run = run_tool('check_downstream', exports['rgb'], str(broken))
    assert run.returncode == 1 and 'not valid Python' in run.stderr
