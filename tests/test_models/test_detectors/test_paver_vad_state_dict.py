"""The transferable state_dict of the VAD-Tiny and VAD-Base model configs
has exactly VAD's key names and shapes (docs/method.md, section 7), and so
do the transfer package's targets."""
import os.path as osp

import pytest
import torch
from mmengine import Config

from mmdet3d.utils import register_all_modules
from tests.conftest import build_model

register_all_modules(init_default_scope=True)
import projects.paver.models  # noqa: E402,F401

ROOT = osp.dirname(
    osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))
CFG_DIR = osp.join(ROOT, 'configs', 'paver', '_base_', 'models')


def _bn(prefix, c):
    return {
        f'{prefix}.weight': (c, ),
        f'{prefix}.bias': (c, ),
        f'{prefix}.running_mean': (c, ),
        f'{prefix}.running_var': (c, ),
        f'{prefix}.num_batches_tracked': ()
    }


def resnet50_keys():
    """torchvision / mmdet ResNet-50 names (mmdet 2.x and 3.x agree)."""
    keys = {'img_backbone.conv1.weight': (64, 3, 7, 7)}
    keys.update(_bn('img_backbone.bn1', 64))
    inplanes = 64
    for stage, (blocks, planes) in enumerate(
            zip((3, 4, 6, 3), (64, 128, 256, 512)), start=1):
        for j in range(blocks):
            p = f'img_backbone.layer{stage}.{j}'
            cin = inplanes if j == 0 else planes * 4
            keys[f'{p}.conv1.weight'] = (planes, cin, 1, 1)
            keys.update(_bn(f'{p}.bn1', planes))
            keys[f'{p}.conv2.weight'] = (planes, planes, 3, 3)
            keys.update(_bn(f'{p}.bn2', planes))
            keys[f'{p}.conv3.weight'] = (planes * 4, planes, 1, 1)
            keys.update(_bn(f'{p}.bn3', planes * 4))
            if j == 0:
                keys[f'{p}.downsample.0.weight'] = (planes * 4, inplanes, 1, 1)
                keys.update(_bn(f'{p}.downsample.1', planes * 4))
        inplanes = planes * 4
    return keys


def fpn_keys(in_channels, num_outs):
    keys = {}
    for i, c in enumerate(in_channels):
        keys[f'img_neck.lateral_convs.{i}.conv.weight'] = (256, c, 1, 1)
        keys[f'img_neck.lateral_convs.{i}.conv.bias'] = (256, )
    for i in range(num_outs):  # extra levels: 3x3 stride-2 convs on output
        keys[f'img_neck.fpn_convs.{i}.conv.weight'] = (256, 256, 3, 3)
        keys[f'img_neck.fpn_convs.{i}.conv.bias'] = (256, )
    return keys


def bev_keys(bev_h, bev_w, num_layers, num_levels):
    h = 'pts_bbox_head.'
    t = h + 'transformer.'
    keys = {
        h + 'bev_embedding.weight': (bev_h * bev_w, 256),
        h + 'positional_encoding.row_embed.weight': (bev_h, 128),
        h + 'positional_encoding.col_embed.weight': (bev_w, 128),
        t + 'level_embeds': (4, 256),
        t + 'cams_embeds': (6, 256),
        t + 'can_bus_mlp.0.weight': (128, 18),
        t + 'can_bus_mlp.0.bias': (128, ),
        t + 'can_bus_mlp.2.weight': (256, 128),
        t + 'can_bus_mlp.2.bias': (256, ),
        t + 'can_bus_mlp.norm.weight': (256, ),
        t + 'can_bus_mlp.norm.bias': (256, ),
    }
    lv = num_levels
    for n in range(num_layers):
        p = f'{t}encoder.layers.{n}.'
        tsa, sca = p + 'attentions.0.', p + 'attentions.1.'
        dfm = sca + 'deformable_attention.'
        keys.update({
            # 2 queue x 8 heads x 1 level x 4 points x 2, in 2 x 256.
            tsa + 'sampling_offsets.weight': (128, 512),
            tsa + 'sampling_offsets.bias': (128, ),
            tsa + 'attention_weights.weight': (64, 512),
            tsa + 'attention_weights.bias': (64, ),
            tsa + 'value_proj.weight': (256, 256),
            tsa + 'value_proj.bias': (256, ),
            tsa + 'output_proj.weight': (256, 256),
            tsa + 'output_proj.bias': (256, ),
            # 8 heads x L levels x 8 points x 2.
            dfm + 'sampling_offsets.weight': (128 * lv, 256),
            dfm + 'sampling_offsets.bias': (128 * lv, ),
            dfm + 'attention_weights.weight': (64 * lv, 256),
            dfm + 'attention_weights.bias': (64 * lv, ),
            dfm + 'value_proj.weight': (256, 256),
            dfm + 'value_proj.bias': (256, ),
            sca + 'output_proj.weight': (256, 256),
            sca + 'output_proj.bias': (256, ),
            p + 'ffns.0.layers.0.0.weight': (512, 256),
            p + 'ffns.0.layers.0.0.bias': (512, ),
            p + 'ffns.0.layers.1.weight': (256, 512),
            p + 'ffns.0.layers.1.bias': (256, ),
        })
        for k in range(3):
            keys[f'{p}norms.{k}.weight'] = (256, )
            keys[f'{p}norms.{k}.bias'] = (256, )
    return keys


EXPECTED = {
    'paver_vad-tiny.py': dict(fpn=([2048], 1), bev=(100, 100, 3, 1)),
    'paver_vad-base.py':
    dict(fpn=([512, 1024, 2048], 4), bev=(200, 200, 6, 4)),
}


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_transfer_target_keys_equal_the_keys_written_out_here(name):
    """The package derives its keys from a spec; these are written out
    from VAD's module structure independently."""
    from projects.paver.transfer import TARGETS
    exp = EXPECTED[name]
    expected = resnet50_keys()
    expected.update(fpn_keys(*exp['fpn']))
    expected.update(bev_keys(*exp['bev']))
    target = TARGETS[name[len('paver_'):-len('.py')]]
    assert dict(target.expected_keys()) == expected


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_transferable_keys_and_shapes_equal_vad(name):
    model = build_model(Config.fromfile(osp.join(CFG_DIR, name)).model)
    exp = EXPECTED[name]
    expected = resnet50_keys()
    expected.update(fpn_keys(*exp['fpn']))
    expected.update(bev_keys(*exp['bev']))
    state = model.state_dict()
    got = {
        k: tuple(v.shape)
        for k, v in state.items() if not k.startswith('paver_head.')
    }
    missing = sorted(set(expected) - set(got))
    extra = sorted(set(got) - set(expected))
    assert not missing and not extra, (missing[:10], extra[:10])
    wrong = {
        k: (got[k], expected[k])
        for k in expected if got[k] != expected[k]
    }
    assert not wrong
    head = {
        k: tuple(v.shape)
        for k, v in state.items() if k.startswith('paver_head.')
    }
    assert head == {
        'paver_head.mask_token': (1, 256, 1, 1),
        'paver_head.projector.weight': (16, 256, 1, 1),
        'paver_head.projector.bias': (16, ),
        'paver_head.mlp.0.weight': (256, 20),
        'paver_head.mlp.0.bias': (256, ),
        'paver_head.mlp.2.weight': (2, 256),
        'paver_head.mlp.2.bias': (2, ),
    }
    assert sum(p.numel() for p in model.paver_head.parameters()) == 10258
    tr = model.pts_bbox_head.transformer
    assert tr.rotate_center == (100, 100)
    assert tr.encoder.num_points_in_pillar == 4
    assert all(isinstance(v, torch.Tensor) for v in state.values())
