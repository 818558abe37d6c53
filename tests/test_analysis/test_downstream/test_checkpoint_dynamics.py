"""Checkpoint dynamics on chains written here, with the numbers worked out
by hand.

Downstream checkpoints are written as mmcv 1.x ``save_checkpoint`` writes
them for hustvl/VAD and GenAD (``mmcv/runner/checkpoint.py``:
``{'meta': {'mmcv_version', 'time', 'epoch', 'iter', 'CLASSES', ...},
'state_dict': ..., 'optimizer': ...}``), with the ``module.`` prefix a
wrapped model's state dict carries; the encoder keys are hustvl/VAD's
(``VAD.py``: ``img_backbone``, ``img_neck``, ``pts_bbox_head``), which are
PAVER's.
"""
import json
import math
import os.path as osp
from collections import OrderedDict

import pytest
import torch

from projects.paver.analysis.downstream.checkpoint_dynamics import (
    GROUPS, CheckpointDynamicsError, analyse_chain, compare_entries,
    format_dynamics, groups_of, is_buffer, read_chain_entry, write_dynamics)
from projects.paver.transfer import EXPORT_FORMAT, TARGETS, expected_keys
from tests.conftest import run_tool

BB = 'img_backbone.'
TR = 'pts_bbox_head.transformer.'


def _t(*values):
    return torch.tensor(values, dtype=torch.float32)


def _reference():
    """A small encoder touching every group, a BN buffer pair, the PAVER
    head's mask token and a key that never transfers."""
    return OrderedDict([
        (BB + 'conv1.weight', _t(1., 2., 3., 4.).reshape(2, 2)),
        (BB + 'bn1.running_mean', _t(0., 0.)),
        (BB + 'bn1.num_batches_tracked', torch.tensor(0)),
        (BB + 'layer1.0.conv1.weight', _t(1., 1., 1.)),
        ('img_neck.lateral_convs.0.conv.weight', _t(1., 0., 0., 0.)),
        ('pts_bbox_head.bev_embedding.weight', torch.ones(2, 2)),
        ('pts_bbox_head.positional_encoding.row_embed.weight', _t(1., 1.)),
        (TR + 'level_embeds', _t(3., 4.).reshape(1, 2)),
        (TR + 'cams_embeds', torch.eye(2)),
        (TR + 'can_bus_mlp.0.weight', _t(0., 5.)),
        (TR + 'encoder.layers.0.ffns.0.weight', _t(1., 2.)),
        (TR + 'encoder.layers.1.norms.0.weight', _t(2., 0.)),
        ('paver_head.mask_token', _t(3., 4.).reshape(1, 2, 1, 1)),
        ('paver_head.projector.weight', _t(7., 7.)),
    ])


def _perturbed():
    sd = OrderedDict((k, v.clone()) for k, v in _reference().items())
    sd[BB + 'conv1.weight'][1, 1] = 8.0  # backbone: one element +4
    sd[BB + 'bn1.running_mean'] += 9.0  # a buffer: must not count
    sd[BB + 'bn1.num_batches_tracked'] += 100
    sd['img_neck.lateral_convs.0.conv.weight'] = _t(0., 1., 0., 0.)
    sd['pts_bbox_head.bev_embedding.weight'] *= 2.0
    sd[TR + 'can_bus_mlp.0.weight'] = _t(0., -5.)
    sd[TR + 'encoder.layers.1.norms.0.weight'] = _t(2., 1.)
    sd['paver_head.mask_token'] = _t(0., 5.).reshape(1, 2, 1, 1)
    sd['paver_head.projector.weight'] = _t(-7., 0.)
    return sd


def _runner_ckpt(path, state_dict, epoch):
    torch.save(
        dict(meta=dict(epoch=epoch, iter=10 * epoch), state_dict=state_dict),
        path)
    return str(path)


def _export(path, state_dict, target='vad-tiny'):
    enc = OrderedDict(
        (k, v) for k, v in state_dict.items() if not k.startswith('paver_'))
    torch.save(
        dict(state_dict=enc, meta=dict(format=EXPORT_FORMAT, target=target)),
        path)
    return str(path)


def _mmcv1_downstream(path, state_dict, epoch=30):
    meta = dict(
        mmcv_version='1.4.0',
        time='Sat Dec 19 01:00:00 2026',
        epoch=epoch,
        iter=epoch * 1759,
        CLASSES=('car', 'truck'))
    sd = OrderedDict(('module.' + k, v) for k, v in state_dict.items())
    sd['module.pts_bbox_head.transformer.decoder.layers.0.w'] = _t(1., 2.)
    sd['module.pts_bbox_head.ego_fut_decoder.weight'] = _t(3.)
    optimizer = dict(state={}, param_groups=[dict(lr=2e-4, params=[0, 1])])
    torch.save(dict(meta=meta, state_dict=sd, optimizer=optimizer), path)
    return str(path)


def _chain(tmp_path):
    return [
        _runner_ckpt(tmp_path / 'epoch_0.pth', _reference(), 0),
        _runner_ckpt(tmp_path / 'epoch_1.pth', _perturbed(), 1),
        _export(tmp_path / 'export.pth', _perturbed()),
    ]


def test_known_perturbations_exact(tmp_path):
    report = analyse_chain(_chain(tmp_path), by_layer=True)
    assert [c['kind'] for c in report['chain']] == ['paver', 'paver', 'export']
    assert [c['parameters'] for c in report['chain']] == [10, 10, 10]
    assert report['chain'][0]['buffers_left_out'] == 2
    g = report['comparisons'][0]['groups']
    exp = {
        # group: (rel L2, cosine, unchanged, elements, changed, tensors)
        'image_backbone':
        (4 / math.sqrt(33), 49 / (9 * math.sqrt(33)), 6, 7, 1, 2),
        'image_neck': (math.sqrt(2), 0.0, 2, 4, 1, 1),
        'bev_queries': (1.0, 1.0, 0, 4, 1, 1),
        'positional_encoding': (0.0, 1.0, 2, 2, 0, 1),
        'embeddings': (10 / math.sqrt(52), 2 / 52, 7, 8, 1, 3),
        'bev_encoder': (1 / 3, 9 / (3 * math.sqrt(10)), 3, 4, 1, 2),
        'all':
        (math.sqrt(123 / 101), 70 / math.sqrt(101 * 162), 20, 29, 5, 10),
        'image_backbone.stem':
        (4 / math.sqrt(30), 46 / math.sqrt(30 * 78), 3, 4, 1, 1),
        'image_backbone.layer1': (0.0, 1.0, 3, 3, 0, 1),
        'bev_encoder.layer0': (0.0, 1.0, 2, 2, 0, 1),
        'bev_encoder.layer1': (0.5, 2 / math.sqrt(5), 1, 2, 1, 1),
    }
    assert list(g) == list(exp)
    for group, (rel, cos, same, numel, changed, tensors) in exp.items():
        row = g[group]
        assert row['rel_l2'] == pytest.approx(rel, abs=1e-12), group
        assert row['cosine'] == pytest.approx(cos, abs=1e-12), group
        assert (row['unchanged'], row['elements'], row['tensors_changed'],
                row['tensors']) == (same, numel, changed, tensors), group
        assert row['unchanged_share'] == same / numel
    # The export holds epoch_1's encoder: the same change against epoch_0.
    assert report['comparisons'][1]['groups'] == g
    # Mask token (3, 4) -> (0, 5): norms 5 and 5, cosine 20 / 25.
    assert report['mask_token'] == [
        dict(label='epoch_0', norm=5.0, cosine_to_first=1.0),
        dict(label='epoch_1', norm=5.0, cosine_to_first=0.8)
    ]
    # One line per checkpoint of the chain first: label, kind, counts.
    lines = format_dynamics(report).splitlines()
    assert [line.split()[:2] for line in lines[:3]] == [['epoch_0', 'paver'],
                                                        ['epoch_1', 'paver'],
                                                        ['export', 'export']]
    assert lines[0].split()[2:] == [
        '10', 'parameter', 'tensors', '(2', 'buffers', 'left', 'out)',
        str(tmp_path / 'epoch_0.pth')
    ]
    # A group's row: rel L2, cosine, unchanged elements and their percent,
    # changed of all tensors.
    assert 'image_backbone' + ' ' * 18 + '0.6963    0.9478' + ' ' * 13 + \
        '6  85.714%    1/2   ' in lines
    assert format_dynamics(report).endswith(
        '\nmask token: epoch_0 norm 5.0000 cos 1.0000, '
        'epoch_1 norm 5.0000 cos 0.8000')
    # Without a PAVER head (two exports) there is no mask-token line.
    exports = [
        _export(tmp_path / f'e{i}.pth', sd)
        for i, sd in enumerate((_reference(), _perturbed()))
    ]
    assert 'mask token' not in format_dynamics(analyse_chain(exports))


def test_consecutive_pairs(tmp_path):
    report = analyse_chain(_chain(tmp_path), pairs='consecutive')
    first, second = report['comparisons']
    assert (first['label'], first['reference']) == ('epoch_1', 'epoch_0')
    assert (second['label'], second['reference']) == ('export', 'epoch_1')
    # Every group of the model (module level; 'all' included).
    assert list(second['groups']) == list(first['groups'])
    assert len(second['groups']) == 7 and 'all' in second['groups']
    for row in second['groups'].values():
        assert row['rel_l2'] == 0.0 and row['cosine'] == pytest.approx(1.0)
        assert row['unchanged_share'] == 1.0 and row['tensors_changed'] == 0
    assert 'bev_encoder.layer0' not in second['groups']  # no --by-layer
    assert 'epoch_1 vs epoch_0' in format_dynamics(report)


def test_mmcv1_downstream_with_module_prefix(tmp_path):
    encoder = OrderedDict((k, v) for k, v in _perturbed().items()
                          if not k.startswith('paver_head'))
    path = _mmcv1_downstream(tmp_path / 'epoch_30.pth', encoder)
    entry = read_chain_entry(path)
    assert entry.kind == 'encoder' and entry.mask_token is None
    assert entry.label == 'epoch_30'  # the file stem unless given
    # Module-level groups unless asked per layer.
    ref = read_chain_entry(
        _runner_ckpt(tmp_path / 'epoch_0.pth', _reference(), 0))
    assert list(compare_entries(entry, ref)) == list(GROUPS) + ['all']
    assert read_chain_entry(path, 'VAD e30').label == 'VAD e30'
    assert list(entry.params) == [k for k in encoder if not is_buffer(k)]
    assert entry.num_buffers == 2
    report = analyse_chain(
        [_runner_ckpt(tmp_path / 'epoch_0.pth', _reference(), 0), path])
    assert report['comparisons'][0]['groups']['all']['tensors_changed'] == 5


def test_occupancy_baseline_checkpoints_read_as_paver_ones(tmp_path):
    """The same encoder with the occupancy head instead of the PAVER head:
    the same parameters compared, no mask token, the same changes."""

    def occ(sd):
        out = OrderedDict(
            (k, v) for k, v in sd.items() if not k.startswith('paver_head'))
        out['occ_head.predictor.0.weight'] = _t(5., 6.)
        return out

    a = _runner_ckpt(tmp_path / 'occ_0.pth', occ(_reference()), 0)
    b = _runner_ckpt(tmp_path / 'occ_1.pth', occ(_perturbed()), 1)
    entry = read_chain_entry(b)
    assert entry.kind == 'occupancy' and entry.mask_token is None
    paver = read_chain_entry(_chain(tmp_path)[1])
    assert list(entry.params) == list(paver.params)
    ours = analyse_chain([a, b])['comparisons'][0]['groups']
    theirs = analyse_chain(_chain(tmp_path)[:2])['comparisons'][0]['groups']
    assert ours == theirs
    assert ours['all']['tensors_changed'] == 5


def test_vad_tiny_has_252_parameters(tmp_path):
    # VAD-Tiny's 411 transferred tensors, written as VAD's fine-tuned
    # checkpoint (module. prefix, decoders beside): 252 parameters are
    # compared, its 159 BN buffers left out.
    shapes = expected_keys(TARGETS['vad-tiny'].spec)
    assert len(shapes) == 411
    assert sum(is_buffer(k) for k in shapes) == 159
    # Each tensor one constant, stored as a stride-0 view (one element).
    ref = OrderedDict()
    for i, (k, shape) in enumerate(shapes.items()):
        if not shape:  # num_batches_tracked
            ref[k] = torch.tensor(i, dtype=torch.int64)
            continue
        ref[k] = torch.full((1, ) * len(shape), float(i % 7 + 1)).expand(shape)
    moved = OrderedDict(ref)
    key = next(
        k for k in shapes
        if k.startswith(TR + 'encoder.layers.2.') and k.endswith('bias'))
    moved[key] = torch.zeros(shapes[key])
    a = _mmcv1_downstream(tmp_path / 'a.pth', ref)
    b = _mmcv1_downstream(tmp_path / 'b.pth', moved)
    entry = read_chain_entry(a)
    assert (len(entry.params), entry.num_buffers) == (252, 159)
    assert entry.kind == 'encoder'
    g = analyse_chain([a, b])['comparisons'][0]['groups']
    assert (g['all']['tensors_changed'], g['all']['tensors']) == (1, 252)
    assert g['bev_encoder']['rel_l2'] > 0 and g['image_backbone'][
        'rel_l2'] == 0.0


def test_error_encoder_does_not_match_the_first(tmp_path):
    first = _runner_ckpt(tmp_path / 'epoch_0.pth', _reference(), 0)
    no_neck = _perturbed()
    del no_neck['img_neck.lateral_convs.0.conv.weight']
    path = _runner_ckpt(tmp_path / 'no_neck.pth', no_neck, 1)
    with pytest.raises(
            CheckpointDynamicsError,
            match=r'no_neck.pth: its encoder does not match the first '
            r".*groups missing entirely: image_neck; 1 missing: "
            r'img_neck.lateral_convs.0.conv.weight'):
        analyse_chain([first, path])
    other = _perturbed()
    other[TR + 'encoder.layers.1.norms.0.weight'] = _t(1., 2., 3.)
    path = _runner_ckpt(tmp_path / 'other.pth', other, 1)
    with pytest.raises(
            CheckpointDynamicsError,
            match=r'other.pth: .*1 other shape: pts_bbox_head.transformer.'
            r'encoder.layers.1.norms.0.weight \(3,\) \(first: \(2,\)\)'):
        analyse_chain([first, path])
    # Many keys: the first 5 are named and the rest counted.
    extra = OrderedDict(_perturbed())
    for i in range(7):
        extra[f'{TR}encoder.layers.{i + 2}.ffns.0.weight'] = _t(1.)
    path = _runner_ckpt(tmp_path / 'extra.pth', extra, 1)
    with pytest.raises(CheckpointDynamicsError) as listed:
        analyse_chain([first, path])
    named = str(listed.value).split('7 not in the first: ')[1]
    assert named.endswith(' (+2 more)') and named.count('ffns.0.weight') == 5
    # Five are all named, the sixth is counted.
    for n, tail in ((5, 'layers.6.ffns.0.weight'), (6, ' (+1 more)')):
        path = _runner_ckpt(tmp_path / f'extra{n}.pth',
                            OrderedDict(list(extra.items())[:-7 + n]), 1)
        with pytest.raises(CheckpointDynamicsError) as listed:
            analyse_chain([first, path])
        assert str(listed.value).endswith(tail), n


def test_error_non_finite_and_no_encoder(tmp_path):
    bad = _perturbed()
    bad['pts_bbox_head.bev_embedding.weight'][0, 1] = float('nan')
    path = _runner_ckpt(tmp_path / 'nan.pth', bad, 1)
    with pytest.raises(
            CheckpointDynamicsError,
            match=r'nan.pth: non-finite encoder tensors: pts_bbox_head.'
            r'bev_embedding.weight \(1 NaN, 0 inf of 4 values\)'):
        read_chain_entry(path)
    # Many bad tensors: the message names the first 10 (of 12).
    many = OrderedDict(
        (f'{TR}encoder.layers.{i}.ffns.0.weight', _t(float('inf')))
        for i in range(12))
    with pytest.raises(CheckpointDynamicsError) as named:
        read_chain_entry(_runner_ckpt(tmp_path / 'inf.pth', many, 1))
    assert str(named.value).count('(0 NaN, 1 inf of 1 values)') == 10
    assert 'layers.9.' in str(named.value)
    assert 'layers.10.' not in str(named.value)
    path = _runner_ckpt(tmp_path / 'head.pth',
                        {'paver_head.mask_token': _t(1.)}, 1)
    with pytest.raises(CheckpointDynamicsError, match='head.pth: no encoder'):
        read_chain_entry(path)
    with pytest.raises(CheckpointDynamicsError, match='at least two'):
        analyse_chain([path])


def test_tool_end_to_end(tmp_path):
    out = tmp_path / 'out'
    proc = run_tool('analysis/checkpoint_dynamics', *_chain(tmp_path),
                    '--by-layer', '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    assert 'epoch_1 vs epoch_0' in proc.stdout
    assert 'image_neck' in proc.stdout and '1.4142' in proc.stdout
    report = json.loads((out / 'checkpoint_dynamics.json').read_text())
    assert report['comparisons'][1]['label'] == 'export'
    assert osp.getsize(out / 'checkpoint_dynamics.png') > 1000


def test_groups_of_a_key():
    layer = TR + 'encoder.layers.2.ffns.0.layers.0.0.weight'
    assert groups_of(layer) == ['bev_encoder', 'all']
    assert groups_of(
        layer, by_layer=True) == ['bev_encoder', 'all', 'bev_encoder.layer2']
    assert groups_of(
        BB + 'conv1.weight',
        by_layer=True) == ['image_backbone', 'all', 'image_backbone.stem']
    assert groups_of(BB + 'layer3.1.conv2.weight', by_layer=True)[-1] == \
        'image_backbone.layer3'
    assert groups_of('pts_bbox_head.motion_decoder.weight') == []


@pytest.mark.parametrize('pairs, first, title',
                         [('first', 'epoch_0', 'the first checkpoint'),
                          ('consecutive', 'epoch_1', 'the checkpoint before')])
def test_figure_positions_and_title(tmp_path, monkeypatch, pairs, first,
                                    title):
    """Against the first checkpoint the figure starts at the reference
    itself (0 and 1); consecutive pairs start at the first comparison."""
    import projects.paver.visualization.downstream_figures as figures
    drawn = []
    monkeypatch.setattr(
        figures, 'save_dynamics_figure',
        lambda positions, rel, cos, path, text: drawn.append(
            (positions, rel, cos, text)) or path)
    report = analyse_chain(_chain(tmp_path), pairs=pairs)
    write_dynamics(report, str(tmp_path / 'out'))
    (positions, rel, cos, text), = drawn
    assert positions[0] == first and positions[-1] == 'export'
    assert len(rel['all']) == len(cos['all']) == len(positions)
    if pairs == 'first':
        assert (rel['all'][0], cos['all'][0]) == (0.0, 1.0)
    assert text == f'Encoder parameters (buffers left out); θ₀: {title}'


def test_a_chain_without_a_group_and_mask_token_at_first(tmp_path):
    """Encoders without a neck: the groups after it are still compared;
    a mask token first met in the second checkpoint is its own first."""
    ref, moved = _reference(), _perturbed()
    for sd in (ref, moved):
        del sd['img_neck.lateral_convs.0.conv.weight']
    paths = [
        _export(tmp_path / 'e0.pth', ref),
        _runner_ckpt(tmp_path / 'e1.pth', moved, 1),
        _runner_ckpt(tmp_path / 'e2.pth', ref, 2)
    ]
    report = analyse_chain(paths)
    assert list(report['comparisons'][0]['groups']) == [
        'image_backbone', 'bev_queries', 'positional_encoding', 'embeddings',
        'bev_encoder', 'all'
    ]
    assert report['mask_token'] == [
        dict(label='e1', norm=5.0, cosine_to_first=1.0),
        dict(label='e2', norm=5.0, cosine_to_first=0.8)
    ]


def test_an_export_of_an_unknown_target_keeps_its_names(tmp_path):
    entry = read_chain_entry(
        _export(tmp_path / 'e.pth', _perturbed(), target='a-later-model'))
    assert entry.kind == 'export' and len(entry.params) == 10


def test_a_two_checkpoint_chain_written_twice(tmp_path):
    """One comparison is enough for the files, and writing into the same
    folder again replaces them."""
    report = analyse_chain(_chain(tmp_path)[:2])
    first = write_dynamics(report, str(tmp_path / 'out'))
    assert write_dynamics(report, str(tmp_path / 'out')) == first
    with open(first[0]) as f:
        assert json.load(f)['comparisons'][0]['label'] == 'epoch_1'


def test_a_group_set_to_zero_has_no_cosine(tmp_path):
    """A group whose tensors are all zero in the later checkpoint has no
    direction: cosine nan, relative change 1."""
    zeroed = _reference()
    zeroed[TR + 'level_embeds'] = torch.zeros(1, 2)
    zeroed[TR + 'cams_embeds'] = torch.zeros(2, 2)
    zeroed[TR + 'can_bus_mlp.0.weight'] = torch.zeros(2)
    paths = [
        _runner_ckpt(tmp_path / 'a.pth', _reference(), 0),
        _runner_ckpt(tmp_path / 'b.pth', zeroed, 1)
    ]
    groups = analyse_chain(paths)['comparisons'][0]['groups']
    # level_embeds, cams_embeds and the CAN-bus MLP: the embeddings group.
    row = groups['embeddings']
    assert (row['tensors_changed'], row['tensors']) == (3, 3)
    assert row['rel_l2'] == 1.0 and math.isnan(row['cosine'])
    assert not math.isnan(groups['all']['cosine'])
    # From the zeroed group to the reference: no norm to be relative to.
    row = analyse_chain(paths[::-1])['comparisons'][0]['groups']['embeddings']
    assert math.isnan(row['rel_l2']) and math.isnan(row['cosine'])
    assert [g for g, r in groups.items()
            if r['tensors_changed']] == ['embeddings', 'all']
