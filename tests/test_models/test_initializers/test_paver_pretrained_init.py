"""init_cfg=dict(type='PaverPretrained'): the encoder of a PAVER checkpoint
into a downstream model built from scratch, with counts and loud failures."""
import copy
from collections import OrderedDict

import pytest
import torch
from mmengine.model import BaseModule
from mmengine.registry import DefaultScope, build_from_cfg

from mmdet3d.registry import MODELS
from mmdet3d.utils import register_all_modules
from projects.paver.models.initializers import (PaverPretrainedInit,
                                                load_encoder_weights)
from projects.paver.transfer import ENCODER_LAYERS, is_transferable

register_all_modules(init_default_scope=True)

IMG_HW = (64, 96)


def _build(cfg, seed, init_cfg=None):
    cfg = copy.deepcopy(cfg)
    if init_cfg is not None:
        cfg['init_cfg'] = init_cfg
    torch.manual_seed(seed)
    model = MODELS.build(cfg)
    model.init_weights()
    return model.eval()


@pytest.fixture(scope='module')
def source(small_model_cfg, tmp_path_factory):
    """A reduced-size PAVER model, BN statistics moved off their defaults,
    saved as a DDP mmengine checkpoint (with head, optimizer, hub)."""
    from tests.test_transfer._checkpoints import paver_checkpoint
    model = _build(small_model_cfg, seed=0)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for k, t in model.state_dict().items():
            if k.endswith('running_mean'):
                t.copy_(torch.randn(t.shape, generator=g) * 0.1)
            elif k.endswith('running_var'):
                t.copy_(torch.rand(t.shape, generator=g) + 0.5)
    path = str(tmp_path_factory.mktemp('init') / 'epoch_1.pth')
    torch.save(paver_checkpoint(model.state_dict(), with_head=False), path)
    return model, path


def _bev(model, make_metas):
    g = torch.Generator().manual_seed(5)
    imgs = torch.randn(1, 6, 3, *IMG_HW, generator=g) * 50
    with torch.no_grad():
        return model.extract_feat(dict(imgs=imgs), make_metas(1, IMG_HW))


def _encoder_equal(a, b, keys=None):
    sa, sb = a.state_dict(), b.state_dict()
    keys = keys or [k for k in sa if is_transferable(k)]
    return [k for k in keys if not torch.equal(sa[k], sb[k])]


def test_registered_for_every_scope(tmp_path):
    import mmengine.registry

    import mmdet3d.registry
    import mmdet.registry
    for registry in (mmengine.registry.WEIGHT_INITIALIZERS,
                     mmdet.registry.WEIGHT_INITIALIZERS,
                     mmdet3d.registry.WEIGHT_INITIALIZERS):
        assert registry.get('PaverPretrained') is PaverPretrainedInit
    ckpt = str(tmp_path / 'x.pth')
    with DefaultScope.overwrite_default_scope('mmdet3d'):
        init = build_from_cfg(
            dict(type='PaverPretrained', checkpoint=ckpt),
            mmengine.registry.WEIGHT_INITIALIZERS)
    assert isinstance(init, PaverPretrainedInit) and init.checkpoint == ckpt
    with pytest.raises(FileNotFoundError, match='x.pth'):
        init(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match='pair'):
        PaverPretrainedInit(ckpt, mapping=[('a', 'b', 'c')])


def test_downstream_model_gets_the_encoder_and_identical_bev(
        source, small_model_cfg, make_metas, monkeypatch):
    import projects.paver.models.initializers.paver_pretrained_init as ppi
    logs = []
    monkeypatch.setattr(ppi, 'print_log',
                        lambda msg, **kwargs: logs.append(msg))
    src, path = source
    down = _build(
        small_model_cfg,
        seed=1,
        init_cfg=dict(type='PaverPretrained', checkpoint=path))
    assert _encoder_equal(src, down) == []
    # BN buffers and counters came along with the backbone.
    assert torch.equal(down.img_backbone.bn1.running_var,
                       src.img_backbone.bn1.running_var)
    # The PAVER head is not part of the encoder: it keeps its own init.
    assert not torch.equal(down.paver_head.mask_token,
                           src.paver_head.mask_token)
    torch.testing.assert_close(
        _bev(down, make_metas), _bev(src, make_metas), rtol=0, atol=0)
    n_enc = sum(1 for k in src.state_dict() if is_transferable(k))
    n_head = sum(1 for k in src.state_dict() if k.startswith('paver_head.'))
    assert (f'{n_enc} loaded, 0 missing, 0 unexpected, 0 shape-mismatched '
            f'encoder tensors; {n_head} other tensors keep their own init'
            ) in logs[0]


def test_children_would_overwrite_the_load_without_init_children_first(
        source, small_model_cfg):
    """Why the option exists: BaseModule.init_weights defers only
    type='Pretrained'; the children's own init runs after ours."""
    src, path = source
    down = _build(
        small_model_cfg,
        seed=1,
        init_cfg=dict(
            type='PaverPretrained', checkpoint=path,
            init_children_first=False))
    overwritten = _encoder_equal(src, down)
    assert 'img_backbone.conv1.weight' in overwritten
    assert any('encoder.layers.0.attentions.0' in k for k in overwritten)


def test_nothing_loaded_fails_loudly(source, small_model_cfg, tmp_path):
    src, _ = source
    head_only = str(tmp_path / 'head_only.pth')
    torch.save(
        dict(
            state_dict=OrderedDict((k, v) for k, v in src.state_dict().items()
                                   if k.startswith('paver_head.'))), head_only)
    model = MODELS.build(copy.deepcopy(small_model_cfg))
    with pytest.raises(
            RuntimeError, match='(?s)0 loaded.*nothing of the encoder loads'):
        PaverPretrainedInit(head_only)(model)
    # A prefix that matches nothing is the same failure.
    _, path = source
    with pytest.raises(RuntimeError, match="prefix 'backbone.'"):
        load_encoder_weights(model.img_backbone, path, prefix='backbone.')
    report = load_encoder_weights(model, head_only, allow_empty=True)
    assert report['loaded'] == [] and report['kind'] == 'none'


def test_partial_encoder_fails_with_counts_or_loads_when_allowed(
        source, small_model_cfg, tmp_path):
    src, _ = source
    sd = OrderedDict(src.state_dict())
    layer1 = ENCODER_LAYERS + '1.'
    removed = [k for k in sd if k.startswith(layer1)]
    for k in removed:
        del sd[k]
    bad_key = 'pts_bbox_head.bev_embedding.weight'
    sd[bad_key] = torch.zeros(10, 256)
    sd['img_neck.extra.weight'] = torch.zeros(3)
    partial = str(tmp_path / 'partial.pth')
    torch.save(dict(state_dict=sd), partial)
    n_loaded = sum(1 for k in sd if is_transferable(k)) - 2
    model = _build(small_model_cfg, seed=2)
    before = OrderedDict((k, v.clone()) for k, v in model.state_dict().items())
    with pytest.raises(RuntimeError) as err:
        load_encoder_weights(model, partial)
    msg = str(err.value)
    assert (f'{n_loaded} loaded, {len(removed)} missing, 1 unexpected, 1 '
            'shape-mismatched') in msg
    assert 'only part of the encoder loads' in msg
    assert (f'{bad_key}: checkpoint [10, 256], model [400, 256]') in msg
    assert 'img_neck.extra.weight: [3]' in msg
    # Nothing was copied by the refused load.
    assert all(
        torch.equal(v, before[k]) for k, v in model.state_dict().items())

    report = load_encoder_weights(model, partial, allow_partial=True)
    assert len(report['loaded']) == n_loaded
    assert sorted(report['missing']) == sorted(removed)
    assert report['mismatched'] == [bad_key]
    assert report['unexpected'] == ['img_neck.extra.weight']
    after = model.state_dict()
    assert torch.equal(after[bad_key], before[bad_key])
    assert torch.equal(after['img_backbone.conv1.weight'],
                       src.state_dict()['img_backbone.conv1.weight'])


def test_nan_or_inf_weights_are_refused_by_name(source, small_model_cfg,
                                                tmp_path):
    src, _ = source
    sd = OrderedDict((k, v.clone()) for k, v in src.state_dict().items())
    nan_key = 'img_neck.fpn_convs.0.conv.weight'
    inf_key = 'pts_bbox_head.transformer.cams_embeds'
    sd[nan_key].view(-1)[:3] = float('nan')
    sd[inf_key][0, 0] = float('inf')
    path = str(tmp_path / 'diverged.pth')
    torch.save(dict(state_dict=sd), path)
    model = _build(small_model_cfg, seed=2)
    before = OrderedDict((k, v.clone()) for k, v in model.state_dict().items())
    with pytest.raises(RuntimeError) as err:
        load_encoder_weights(model, path, allow_partial=True)
    msg = str(err.value)
    assert '2 encoder tensors hold NaN or inf' in msg and path in msg
    assert f'{nan_key}: 3 NaN, 0 inf' in msg
    assert f'{inf_key}: 0 NaN, 1 inf' in msg
    assert all(
        torch.equal(v, before[k]) for k, v in model.state_dict().items())


def test_prefix_loads_one_sub_tree(source, small_model_cfg):
    src, path = source
    cfg = copy.deepcopy(small_model_cfg)
    cfg['img_backbone']['init_cfg'] = dict(
        type='PaverPretrained', checkpoint=path, prefix='img_backbone.')
    down = _build(cfg, seed=3)
    backbone = [k for k in src.state_dict() if k.startswith('img_backbone.')]
    assert _encoder_equal(src, down, backbone) == []
    assert 'img_neck.fpn_convs.0.conv.weight' in _encoder_equal(src, down)


class _RenamedBEVModel(BaseModule):
    """A downstream layout with other names for the same parts."""

    def __init__(self, cfg: dict, init_cfg=None) -> None:
        super().__init__(init_cfg)
        self.backbone = MODELS.build(cfg['img_backbone'])
        self.neck = MODELS.build(cfg['img_neck'])
        self.bev = MODELS.build(cfg['pts_bbox_head'])


def test_mapping_loads_a_differently_named_layout(source, small_model_cfg,
                                                  make_metas):
    src, path = source
    torch.manual_seed(4)
    down = _RenamedBEVModel(
        small_model_cfg,
        init_cfg=dict(
            type='PaverPretrained',
            checkpoint=path,
            mapping=dict([('img_backbone.', 'backbone.'),
                          ('img_neck.', 'neck.'),
                          ('pts_bbox_head.', 'bev.')])))
    down.init_weights()
    down.eval()
    ssd, dsd = src.state_dict(), down.state_dict()
    renamed = {
        'img_backbone.': 'backbone.',
        'img_neck.': 'neck.',
        'pts_bbox_head.': 'bev.'
    }
    for k in (k for k in ssd if is_transferable(k)):
        prefix = next(p for p in renamed if k.startswith(p))
        assert torch.equal(dsd[renamed[prefix] + k[len(prefix):]], ssd[k]), k
    g = torch.Generator().manual_seed(5)
    imgs = torch.randn(6, 3, *IMG_HW, generator=g) * 50
    metas = make_metas(1, IMG_HW)
    with torch.no_grad():
        feats = [f[None] for f in down.neck(down.backbone(imgs))]
        bev = down.bev(feats, metas)
    expected = _bev(src, make_metas).flatten(2).permute(0, 2, 1)
    assert torch.equal(bev, expected)
