"""projects.paver.transfer.export: exact key set, plain file, refusals,
atomic write, and the real-frame round trip into a freshly built encoder."""
import fractions
import hashlib
import os
import os.path as osp
import re
from collections import OrderedDict

import pytest
import torch

from projects.paver.transfer import (ENCODER_LAYERS, EXPORT_FORMAT, TARGETS,
                                     TRANSFORMER, CheckpointWriteError,
                                     ExportError, expected_keys,
                                     export_encoder, find_target, group_table,
                                     infer_spec, is_transferable,
                                     spec_from_model_cfg, verify_file)
from tests.test_transfer._checkpoints import (CONFIG_STEM, encoder_state_dict,
                                              paver_checkpoint)

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
LAYER2 = ENCODER_LAYERS + '2.'


def table_row(name: str, tensors: int, parameters: int) -> str:
    """Regex of one row of the ASCII group table."""
    return (rf'\|\s*{re.escape(name)}\s*\|\s*{tensors}\s*\|\s*'
            rf'{parameters:,d}\s*\|')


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


def _refusal(src, out, target=None) -> str:
    with pytest.raises(ExportError) as err:
        export_encoder(src, out, target, quiet=True)
    return str(err.value)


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


def test_assert_builtin_names_the_first_offending_value():
    from projects.paver.transfer.export import assert_builtin
    assert_builtin(dict(a=[1, 2.0, None, 'x', True], b=dict(c=[])))
    with pytest.raises(ExportError, match=r'meta\.a\[1\] is a torch\.Tensor'):
        assert_builtin(dict(a=[1, torch.ones(1)]))
    with pytest.raises(ExportError, match=r'meta\.b\.c is a builtins\.tuple'):
        assert_builtin(dict(b=dict(c=(1, 2))))
    with pytest.raises(ExportError, match=r'meta\[0\]: key 3 is not a str'):
        assert_builtin([{3: 'x'}])


def test_verify_file_names_missing_and_extra_keys(tmp_path):
    path = str(tmp_path / 'written.pth')
    torch.save(
        dict(state_dict=dict(a=torch.ones(1), c=torch.ones(1)), meta={}), path)
    want = dict(state_dict=dict(a=torch.ones(1), b=torch.ones(1)), meta={})
    with pytest.raises(
            CheckpointWriteError,
            match=r"keys differ: missing \['b'\], extra \['c'\]"):
        verify_file(path, want)
    assert verify_file(
        path, dict(state_dict=dict(a=torch.ones(1), c=torch.ones(1)),
                   meta={})) == 2
    # Read back as weights only: a pickled object is refused, named.
    torch.save(dict(state_dict={}, meta={'x': fractions.Fraction(1, 3)}), path)
    with pytest.raises(
            CheckpointWriteError,
            match=r'written.pth: torch.load\(weights_only=True\) failed'):
        verify_file(path, dict(state_dict={}, meta={}))
    # The same values in another dtype differ.
    torch.save(
        dict(state_dict=dict(a=torch.ones(1, dtype=torch.float64)), meta={}),
        path)
    with pytest.raises(
            CheckpointWriteError,
            match=r're-read tensor a differs \(torch.float64 \[1\] vs '
            r'torch.float32 \[1\]\)'):
        verify_file(path, dict(state_dict=dict(a=torch.ones(1)), meta={}))
    # At most ten keys of each kind are named.
    many = {f'k{i:02d}': torch.ones(1) for i in range(11)}
    torch.save(dict(state_dict=many, meta={}), path)
    with pytest.raises(CheckpointWriteError) as listed:
        verify_file(path, dict(state_dict=dict(a=torch.ones(1)), meta={}))
    extra = sorted(many)[:10]
    assert str(listed.value).endswith(f"missing ['a'], extra {extra}")
    torch.save(dict(state_dict={}, meta={}), path)
    with pytest.raises(CheckpointWriteError) as listed:
        verify_file(path, dict(state_dict=many, meta={}))
    assert str(listed.value).endswith(f'missing {extra}, extra []')


def test_meta_values_are_copied_only_when_built_in():
    """The export's meta copies a source value (epoch, iter, the
    normalisation) only when it is None, bool, int, float or str or a
    list/tuple of those (as a list); anything else becomes None, so the
    meta reads back under weights_only."""
    from projects.paver.transfer.export import _plain
    for value in (None, True, 3, 2.5, 'x'):
        assert _plain(value) is value
    assert _plain((1, [2.0, 'a'], None)) == [1, [2.0, 'a'], None]
    assert _plain(torch.tensor(3)) is None
    assert _plain(dict(a=1)) is None
    assert _plain([1, object()]) is None


def test_contract_rows_a_partial_config_leaves_out_come_from_the_spec():
    from projects.paver.transfer.export import _pretraining_contract
    spec = TARGETS['vad-tiny'].spec
    rows = _pretraining_contract({}, {}, spec)
    assert (rows['bev_h'], rows['num_levels']) == (100, 1)
    assert rows['img_norm'] is None  # an input row: unknown, not guessed
    # An export's own contract is taken as it is.
    own = dict(bev_h=7)
    assert _pretraining_contract(dict(contract=own), {}, spec) == own


def test_an_unparsable_config_or_unknown_target_reads_as_unknown():
    """An unparsable config text is no config; a contract check of a
    target this version does not know prints no lines."""
    from projects.paver.transfer.export import (_source_config,
                                                format_contract_check)
    assert _source_config(dict(cfg='model = dict(')) is None
    assert _source_config(dict(cfg='a = 1'))['a'] == 1
    assert format_contract_check(
        dict(
            contract_check=dict(mismatched=['bev_h']),
            target='a-later-model')) == []


def test_config_name_from_the_first_non_empty_text():
    """The config stem: ``config_name``, else mmengine's
    ``experiment_name`` without its ``_{date}_{time}``."""
    from projects.paver.transfer.export import _config_name
    run = 'paver_vad-tiny_20250101_120000'
    assert _config_name(dict(experiment_name=run)) == 'paver_vad-tiny'
    assert _config_name(dict(config_name='a', experiment_name=run)) == 'a'
    for bad in ('', 5, None):
        assert _config_name(dict(config_name=bad,
                                 experiment_name=run)) == 'paver_vad-tiny'
    assert _config_name({}) is None


@pytest.mark.parametrize('target', ['vad-tiny', 'vad-base'])
def test_export_has_exactly_spec_keys_and_reads_weights_only(
        target, sources, tmp_path, capsys):
    src, sd = sources[target]
    out = str(tmp_path / 'enc.pth')
    export_encoder(src, out, target)
    printed = capsys.readouterr().out

    obj = torch.load(out, map_location='cpu', weights_only=True)
    assert type(obj) is dict and set(obj) == {'state_dict', 'meta'}
    exported = obj['state_dict']
    assert type(exported) is dict
    expected = expected_keys(TARGETS[target].spec)
    assert len(expected) == {'vad-tiny': 411, 'vad-base': 499}[target]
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
    spec = TARGETS[target].spec
    with open(src, 'rb') as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    assert meta['format'] == EXPORT_FORMAT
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
        mean=[103.53, 116.28, 123.675], std=[1.0, 1.0, 1.0], bgr_to_rgb=False)
    assert meta['num_tensors'] == len(expected)
    assert meta['num_parameters'] == sum(v.numel() for v in exported.values())
    # One table row per group with its tensor and parameter counts.
    for group, (n, p) in group_table(expected.items()).items():
        assert re.search(table_row(group, n, p), printed), group
        assert meta['groups'][group] == dict(tensors=n, parameters=p)
    assert re.search(
        table_row('total', len(expected), meta['num_parameters']), printed)
    assert f'{len(expected)} tensors identical' in printed
    assert f'wrote {out} ({os.path.getsize(out) / 2**20:.1f} MiB)' in printed
    assert 'paver_head (4)' in printed
    lines = printed.splitlines()
    assert ('  kind    : full PAVER pretraining checkpoint; epoch 2, '
            'iter 3518') in lines
    assert '  dropped : paver_head (4); not copied: optimizer, ' \
        'param_schedulers, message_hub' in lines
    assert f'  config  : {CONFIG_STEM}' in lines
    assert f"  norm    : {meta['image_normalisation']}" in lines


def test_target_is_inferred_and_an_export_re_exports(sources, tmp_path):
    src, _ = sources['vad-tiny']
    out = str(tmp_path / 'enc.pth')
    meta = export_encoder(src, out, quiet=True)
    assert meta['target'] == 'vad-tiny' and meta['source_kind'] == 'paver'
    again = str(tmp_path / 'again.pth')
    meta2 = export_encoder(out, again, target='vad-tiny', quiet=True)
    assert meta2['source_kind'] == 'export'
    assert (meta2['epoch'], meta2['iter']) == (2, 3518)
    a = torch.load(out, weights_only=True)['state_dict']
    b = torch.load(again, weights_only=True)['state_dict']
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ExportError, match='is the source checkpoint'):
        export_encoder(out, out, quiet=True)


def test_base_checkpoint_as_tiny_is_refused(sources, tmp_path):
    src, _ = sources['vad-base']
    out = str(tmp_path / 'enc.pth')
    err = _refusal(src, out, 'vad-tiny')
    assert 'holds a vad-base encoder' in err and 'not vad-tiny' in err
    assert ('pts_bbox_head.bev_embedding.weight: shape [40000, 256], '
            'expected [10000, 256]') in err
    assert ('img_neck.lateral_convs.0.conv.weight: shape [256, 512, 1, 1],'
            ' expected [256, 2048, 1, 1]') in err
    # Layers 3-5 and FPN laterals 1-2 / outputs 1-3 are not part of Tiny.
    assert f'{3 * 26 + 10} unexpected key(s)' in err
    assert err.endswith('nothing written')
    assert not osp.exists(out)
    assert os.listdir(tmp_path) == []


def test_unknown_target_is_refused(sources, tmp_path):
    src, _ = sources['vad-tiny']
    err = _refusal(src, str(tmp_path / 'enc.pth'), 'vad-huge')
    assert "--target 'vad-huge'" in err and "'vad-tiny'" in err


@pytest.mark.parametrize('target', [None, 'vad-tiny'])
def test_checkpoint_missing_an_encoder_layer_is_refused(
        target, sources, tmp_path):
    _, sd = sources['vad-tiny']
    damaged = OrderedDict(
        (k, v) for k, v in sd.items() if not k.startswith(LAYER2))
    src = _save_variant(tmp_path, damaged)
    out = str(tmp_path / 'enc.pth')
    err = _refusal(src, out, target)
    n_layer_keys = sum(1 for k in sd if k.startswith(LAYER2))
    assert n_layer_keys == 26
    assert f'{n_layer_keys} missing key(s)' in err
    assert (LAYER2 + 'attentions.0.sampling_offsets.weight: shape '
            '[128, 512]') in err
    assert 'encoder does not match vad-tiny' in err
    assert not osp.exists(out)


def test_nan_and_inf_tensors_are_refused(sources, tmp_path):
    _, sd = sources['vad-tiny']
    bad = OrderedDict((k, v.clone()) for k, v in sd.items())
    nan_key = ENCODER_LAYERS + '1.ffns.0.layers.1.weight'
    inf_key = 'img_backbone.layer1.0.bn1.running_var'
    bad[nan_key][3, 7] = float('nan')
    bad[inf_key][0] = float('inf')
    src = _save_variant(tmp_path, bad)
    out = str(tmp_path / 'enc.pth')
    err = _refusal(src, out)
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

    monkeypatch.setattr(torch, 'save', save_then_die)
    with pytest.raises(KeyboardInterrupt):
        export_encoder(src, str(out), quiet=True)
    assert out.read_bytes() == b'previous export'
    assert sorted(os.listdir(tmp_path)) == ['enc.pth']


def test_re_read_verification_catches_a_corrupted_file(sources, tmp_path,
                                                       monkeypatch):
    src, _ = sources['vad-tiny']
    out = str(tmp_path / 'enc.pth')
    real_save = torch.save
    key = TRANSFORMER + 'cams_embeds'

    def corrupting_save(obj, f, *args, **kwargs):
        sd = dict(obj['state_dict'])
        sd[key] = sd[key] + 1e-3
        real_save(dict(state_dict=sd, meta=obj['meta']), f)

    monkeypatch.setattr(torch, 'save', corrupting_save)
    with pytest.raises(
            CheckpointWriteError, match=f're-read tensor {key} differs'):
        export_encoder(src, out, quiet=True)
    assert os.listdir(tmp_path) == []


def test_checkpoints_without_an_encoder_or_file_are_refused(tmp_path):
    head_only = str(tmp_path / 'head.pth')
    torch.save(paver_checkpoint({}), head_only)
    out = str(tmp_path / 'enc.pth')
    assert 'no transferable encoder key' in _refusal(head_only, out)
    # Encoder keys whose BEV size cannot be read: no target to infer.
    sizeless = str(tmp_path / 'sizeless.pth')
    torch.save(
        paver_checkpoint(
            {'img_backbone.conv1.weight': torch.zeros(64, 3, 7, 7)}), sizeless)
    assert 'cannot infer the target from the checkpoint (unknown size)' in \
        _refusal(sizeless, out)
    missing = str(tmp_path / 'nope.pth')
    with pytest.raises(
            FileNotFoundError, match=f'checkpoint not found: {missing}'):
        export_encoder(missing, out, quiet=True)
    assert not osp.exists(out)


@pytest.mark.parametrize('name', ['tiny', 'base'])
def test_spec_equals_the_built_model_configs(name):
    """The key list comes from the config's numbers and equals the state
    dict of the model that config builds (docs/method.md, section 7)."""
    from mmengine import Config

    from mmdet3d.registry import MODELS
    from mmdet3d.utils import register_all_modules
    register_all_modules(init_default_scope=True)
    import projects.paver.models  # noqa: F401
    cfg = Config.fromfile(
        osp.join(ROOT, 'configs', 'paver', '_base_', 'models',
                 f'paver_vad-{name}.py'))
    spec = spec_from_model_cfg(cfg.model)
    assert spec == TARGETS[f'vad-{name}'].spec
    model = MODELS.build(cfg.model)
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    encoder = {k: s for k, s in shapes.items() if is_transferable(k)}
    assert encoder == dict(expected_keys(spec))
    assert find_target(infer_spec(encoder)) == f'vad-{name}'
    rest = {k.split('.')[0] for k in shapes if not is_transferable(k)}
    assert rest == {'paver_head'}
