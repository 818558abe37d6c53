"""tools/export_encoder.py: exact key set, plain file, refusals, atomic
write, and the real-frame round trip into a freshly built encoder."""
import glob
import hashlib
import os
import os.path as osp
import subprocess
import sys
from collections import OrderedDict

import pytest
import torch

from projects.paver.models import transfer_keys as tk
from tests.conftest import NUSCENES_DEMO_INFO
from tests.test_tools._checkpoints import (
    CONFIG_STEM, encoder_state_dict, load_tool, paver_checkpoint)

ee = load_tool('export_encoder')
ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
LAYER2 = tk.ENCODER_LAYERS + '2.'


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    """Full PAVER checkpoints (mmengine layout, DDP prefix, PAVER head,
    optimizer, message hub) of VAD-Tiny and VAD-Base size."""
    d = tmp_path_factory.mktemp('sources')
    out = {}
    for target, seed in (('vad-tiny', 0), ('vad-base', 1)):
        sd = encoder_state_dict(target, seed)
        path = str(d / f'{target}.pth')
        torch.save(paver_checkpoint(sd), path)
        out[target] = (path, sd)
    return out


def _save_variant(tmp_path, sd, name='variant.pth', **kwargs):
    path = str(tmp_path / name)
    torch.save(paver_checkpoint(sd, **kwargs), path)
    return path


def _assert_builtin(value):
    if isinstance(value, dict):
        assert type(value) is dict
        for k, v in value.items():
            assert type(k) is str
            _assert_builtin(v)
    elif isinstance(value, list):
        assert type(value) is list
        for v in value:
            _assert_builtin(v)
    else:
        assert value is None or type(value) in (bool, int, float, str), value


@pytest.mark.parametrize('target', ['vad-tiny', 'vad-base'])
def test_export_has_exactly_spec_keys_and_reads_weights_only(
        target, sources, tmp_path, capsys):
    src, sd = sources[target]
    out = str(tmp_path / 'enc.pth')
    assert ee.main([src, '--out', out, '--target', target]) == 0
    printed = capsys.readouterr().out

    obj = torch.load(out, map_location='cpu', weights_only=True)
    assert type(obj) is dict and set(obj) == {'state_dict', 'meta'}
    exported = obj['state_dict']
    assert type(exported) is dict
    expected = tk.expected_keys(tk.TARGETS[target])
    assert list(exported) == list(expected)
    assert {k: tuple(v.shape) for k, v in exported.items()} == dict(expected)
    for k, v in exported.items():
        assert v.dtype == sd[k].dtype and torch.equal(v, sd[k]), k
    # BN statistics travel with the backbone.
    assert torch.equal(exported['img_backbone.bn1.running_var'],
                       sd['img_backbone.bn1.running_var'])
    assert int(exported['img_backbone.bn1.num_batches_tracked']) == 1000 + (
        target == 'vad-base')
    # Nothing of the PAVER head, optimizer, schedulers or message hub.
    assert not any(k.startswith(('paver_head', 'module.')) for k in exported)
    assert 'optimizer' not in obj and 'message_hub' not in obj

    meta = obj['meta']
    _assert_builtin(meta)
    spec = tk.TARGETS[target]
    with open(src, 'rb') as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    assert meta['format'] == tk.EXPORT_FORMAT
    assert meta['target'] == target
    assert meta['source_checkpoint'] == osp.abspath(src)
    assert meta['source_sha256'] == sha
    assert (meta['epoch'], meta['iter']) == (2, 3518)
    assert (meta['bev_h'], meta['bev_w']) == (spec.bev_h, spec.bev_w)
    assert meta['num_encoder_layers'] == spec.num_layers
    assert meta['num_levels'] == spec.num_levels
    assert meta['config_name'] == CONFIG_STEM
    assert meta['date'][:2] == '20' and 'T' in meta['date']
    assert meta['camera_order'][0] == 'CAM_FRONT'
    assert meta['image_normalisation'] == dict(
        mean=[103.53, 116.28, 123.675], std=[1.0, 1.0, 1.0],
        bgr_to_rgb=False)
    assert meta['num_tensors'] == len(expected)
    assert meta['num_parameters'] == sum(v.numel()
                                         for v in exported.values())
    # One table row per group with its tensor and parameter counts.
    for group, (n, p) in tk.group_table(expected.items()).items():
        assert f'{group}' in printed and f'{n:>8d}  {p:>12,d}' in printed
        assert meta['groups'][group] == dict(tensors=n, parameters=p)
    assert f'{len(expected)} tensors identical' in printed
    assert 'paver_head (4)' in printed


def test_target_is_inferred_and_an_export_re_exports(sources, tmp_path):
    src, _ = sources['vad-tiny']
    out = str(tmp_path / 'enc.pth')
    meta = ee.export_encoder(src, out, quiet=True)
    assert meta['target'] == 'vad-tiny' and meta['source_kind'] == 'paver'
    again = str(tmp_path / 'again.pth')
    meta2 = ee.export_encoder(out, again, target='vad-tiny', quiet=True)
    assert meta2['source_kind'] == 'export'
    assert (meta2['epoch'], meta2['iter']) == (2, 3518)
    a = torch.load(out, weights_only=True)['state_dict']
    b = torch.load(again, weights_only=True)['state_dict']
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_base_checkpoint_as_tiny_is_refused(sources, tmp_path, capsys):
    src, _ = sources['vad-base']
    out = str(tmp_path / 'enc.pth')
    assert ee.main([src, '--out', out, '--target', 'vad-tiny']) == 1
    err = capsys.readouterr().err
    assert 'holds a vad-base encoder' in err and 'not vad-tiny' in err
    assert ('pts_bbox_head.bev_embedding.weight: shape [40000, 256], '
            'expected [10000, 256]') in err
    assert ('img_neck.lateral_convs.0.conv.weight: shape [256, 512, 1, 1],'
            ' expected [256, 2048, 1, 1]') in err
    # Layers 3-5 and FPN laterals 1-2 / outputs 1-3 are not part of Tiny.
    assert f'{3 * 26 + 10} unexpected key(s)' in err
    assert not osp.exists(out)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize('target', [None, 'vad-tiny'])
def test_checkpoint_missing_an_encoder_layer_is_refused(
        target, sources, tmp_path, capsys):
    _, sd = sources['vad-tiny']
    damaged = OrderedDict((k, v) for k, v in sd.items()
                          if not k.startswith(LAYER2))
    src = _save_variant(tmp_path, damaged)
    out = str(tmp_path / 'enc.pth')
    argv = [src, '--out', out] + (['--target', target] if target else [])
    assert ee.main(argv) == 1
    err = capsys.readouterr().err
    n_layer_keys = sum(1 for k in sd if k.startswith(LAYER2))
    assert n_layer_keys == 26
    assert f'{n_layer_keys} missing key(s)' in err
    assert (LAYER2 + 'attentions.0.sampling_offsets.weight: shape '
            '[128, 512]') in err
    assert not osp.exists(out)


def test_nan_and_inf_tensors_are_refused(sources, tmp_path, capsys):
    _, sd = sources['vad-tiny']
    bad = OrderedDict((k, v.clone()) for k, v in sd.items())
    nan_key = tk.ENCODER_LAYERS + '1.ffns.0.layers.1.weight'
    inf_key = 'img_backbone.layer1.0.bn1.running_var'
    bad[nan_key][3, 7] = float('nan')
    bad[inf_key][0] = float('inf')
    src = _save_variant(tmp_path, bad)
    out = str(tmp_path / 'enc.pth')
    assert ee.main([src, '--out', out]) == 1
    err = capsys.readouterr().err
    assert '2 non-finite key(s)' in err
    assert f'{nan_key}: 1 NaN, 0 inf of 131072 values' in err
    assert f'{inf_key}: 0 NaN, 1 inf of 64 values' in err
    assert not osp.exists(out)


def test_interrupted_write_leaves_no_partial_output(sources, tmp_path,
                                                    monkeypatch):
    src, _ = sources['vad-tiny']
    out = tmp_path / 'enc.pth'
    out.write_bytes(b'previous export')  # must survive a failed export
    real_save = torch.save

    def save_then_die(obj, f, *args, **kwargs):
        real_save({'partial': torch.zeros(1000)}, f)  # bytes hit the disk
        raise KeyboardInterrupt('killed mid-write')

    monkeypatch.setattr(ee.torch, 'save', save_then_die)
    with pytest.raises(KeyboardInterrupt):
        ee.export_encoder(src, str(out), quiet=True)
    assert out.read_bytes() == b'previous export'
    assert sorted(os.listdir(tmp_path)) == ['enc.pth']


def test_re_read_verification_catches_a_corrupted_file(sources, tmp_path,
                                                       monkeypatch):
    src, _ = sources['vad-tiny']
    out = str(tmp_path / 'enc.pth')
    real_save = torch.save
    key = tk.TRANSFORMER + 'cams_embeds'

    def corrupting_save(obj, f, *args, **kwargs):
        sd = dict(obj['state_dict'])
        sd[key] = sd[key] + 1e-3
        real_save(dict(state_dict=sd, meta=obj['meta']), f)

    monkeypatch.setattr(ee.torch, 'save', corrupting_save)
    with pytest.raises(ee.ExportError, match=f're-read tensor {key} differs'):
        ee.export_encoder(src, out, quiet=True)
    assert os.listdir(tmp_path) == []


def test_checkpoints_without_an_encoder_or_file_are_refused(tmp_path,
                                                            capsys):
    head_only = str(tmp_path / 'head.pth')
    torch.save(paver_checkpoint({}), head_only)
    out = str(tmp_path / 'enc.pth')
    assert ee.main([head_only, '--out', out]) == 1
    assert 'no transferable encoder key' in capsys.readouterr().err
    missing = str(tmp_path / 'nope.pth')
    assert ee.main([missing, '--out', out]) == 1
    assert f'checkpoint not found: {missing}' in capsys.readouterr().err
    assert not osp.exists(out)


@pytest.mark.parametrize('name', ['tiny', 'base'])
def test_spec_equals_the_built_model_configs(name):
    """The key list comes from the config's numbers and equals the state
    dict of the model that config builds (spec section 7)."""
    from mmengine import Config

    from mmdet3d.registry import MODELS
    from mmdet3d.utils import register_all_modules
    register_all_modules(init_default_scope=True)
    import projects.paver  # noqa: F401
    cfg = Config.fromfile(
        osp.join(ROOT, 'configs', 'paver', '_base_', 'models',
                 f'paver_vad-{name}.py'))
    spec = tk.spec_from_model_cfg(cfg.model)
    assert spec == tk.TARGETS[f'vad-{name}']
    model = MODELS.build(cfg.model)
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    encoder = {k: s for k, s in shapes.items() if tk.is_transferable(k)}
    assert encoder == dict(tk.expected_keys(spec))
    assert tk.target_of(tk.infer_spec(encoder)) == f'vad-{name}'
    rest = {k.split('.')[0] for k in shapes if not tk.is_transferable(k)}
    assert rest == {'paver_head'}


def _real_frame_inputs(model, demo_dir, scale):
    from mmengine.dataset import pseudo_collate

    from projects.paver.datasets import PaverNuScenesDataset
    dataset = PaverNuScenesDataset(
        ann_file=osp.join(demo_dir, NUSCENES_DEMO_INFO),
        data_root=demo_dir,
        pipeline=[
            dict(type='LoadMultiViewImageFromFiles', num_views=6),
            dict(type='PaverMultiViewScalePad', scale=scale,
                 size_divisor=32),
            dict(type='PaverPack3DInputs', keys=('img', )),
        ])
    batch = model.data_preprocessor(pseudo_collate([dataset[0]]), False)
    return batch['inputs'], [s.metainfo for s in batch['data_samples']]


def test_real_frame_bev_identical_after_export_and_strict_load(
        nuscenes_demo_dir, tmp_path):
    """A trained-looking VAD-Tiny checkpoint -> CLI export -> strict load into
    a freshly built encoder: bit-identical BEV features on the real frame.

    Every tensor of the source (BN statistics included) is moved away from
    its initial value, as training and ImageNet weights would, so any tensor
    the export dropped would change the output. Images are scaled by 0.2
    instead of VAD-Tiny's 0.4 to keep two full-size forwards affordable on
    CPU; the 100 x 100 BEV and all shapes are VAD-Tiny's.
    """
    from mmengine import Config

    from mmdet3d.registry import MODELS
    from mmdet3d.utils import register_all_modules
    register_all_modules(init_default_scope=True)
    import projects.paver  # noqa: F401
    cfg = Config.fromfile(osp.join(ROOT, 'configs', 'paver', '_base_',
                                   'models', 'paver_vad-tiny.py'))
    torch.manual_seed(0)
    source = MODELS.build(cfg.model)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for k, t in source.state_dict().items():
            if k.endswith('num_batches_tracked'):
                t.fill_(7)
            elif k.endswith('running_var'):
                t.copy_(torch.rand(t.shape, generator=g) + 0.5)
            elif k.endswith('running_mean'):
                t.copy_(torch.randn(t.shape, generator=g) * 0.1)
            else:
                t.add_(torch.randn(t.shape, generator=g) * 0.02)
    src = str(tmp_path / 'epoch_1.pth')
    torch.save(paver_checkpoint(source.state_dict(), with_head=False), src)

    out = str(tmp_path / 'paver_vad-tiny_encoder.pth')
    # The CLI as a user runs it: a fresh interpreter, no plugin import.
    run = subprocess.run(
        [sys.executable, osp.join(ROOT, 'tools', 'export_encoder.py'), src,
         '--out', out, '--target', 'vad-tiny'],
        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert run.returncode == 0, run.stderr
    assert 'total                     411    29,326,325' in run.stdout
    exported = torch.load(out, weights_only=True)['state_dict']

    torch.manual_seed(1)
    fresh = MODELS.build(cfg.model)
    del fresh.paver_head  # the encoder alone: the strict check is exact
    key = 'img_backbone.layer4.2.conv3.weight'
    assert not torch.equal(fresh.state_dict()[key], exported[key])
    fresh.load_state_dict(exported, strict=True)

    source.eval()
    fresh.eval()
    inputs, metas = _real_frame_inputs(source, nuscenes_demo_dir, 0.2)
    assert inputs['imgs'].shape == (1, 6, 3, 192, 320)
    with torch.no_grad():
        bev_src = source.extract_feat(inputs, metas)
        bev_new = fresh.extract_feat(inputs, metas)
    assert bev_src.shape == (1, 256, 100, 100)
    assert torch.isfinite(bev_src).all() and bev_src.abs().sum() > 0
    assert torch.equal(bev_src, bev_new)

    # The same export through the prefix loader (init_cfg='PaverPretrained'
    # calls it; tested at reduced size in test_paver_pretrained_init.py).
    from projects.paver.models.initializers import load_encoder_weights
    torch.manual_seed(2)
    down = MODELS.build(cfg.model)
    report = load_encoder_weights(down, out)
    assert report['kind'] == 'export' and len(report['loaded']) == 411
    assert report['missing'] == report['unexpected'] == []
    assert report['mismatched'] == [] and report['num_fresh'] == len(
        [k for k in down.state_dict() if k.startswith('paver_head.')])
    down_sd = down.state_dict()
    assert all(torch.equal(down_sd[k], v) for k, v in exported.items())
    assert glob.glob(str(tmp_path / '.*tmp')) == []
