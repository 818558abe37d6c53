"""projects.paver.transfer.encoder_keys: which keys are the encoder, the
shapes from its numbers and the numbers back from the shapes, the key
renaming, the comparison and its printed tables."""
import dataclasses
import re
from collections import OrderedDict

import pytest
import torch

from projects.paver.transfer import (GROUP_NAMES, TARGETS, TRANSFORMER,
                                     EncoderSpec, compare, expected_keys,
                                     format_problems, group_of, group_table,
                                     infer_spec, is_transferable, non_finite,
                                     revise_keys, spec_from_model_cfg)
from projects.paver.transfer.encoder_keys import (HEAD, PAVER_HEAD_PREFIX,
                                                  STRIP_DDP_PREFIX,
                                                  format_table, has_problems,
                                                  module_of, revise_state_dict)

#: Modules that are never part of an export: the PAVER head, and VAD's (and
#: GenAD's) decoders, reference points, queries and task branches (names
#: from hustvl/VAD's VADHead and VADPerceptionTransformer).
NEVER_TRANSFERRED = (
    PAVER_HEAD_PREFIX,
    TRANSFORMER + 'decoder.',
    TRANSFORMER + 'map_decoder.',
    TRANSFORMER + 'reference_points.',
    TRANSFORMER + 'map_reference_points.',
    HEAD + 'query_embedding.',
    HEAD + 'map_query_embedding.',
    HEAD + 'cls_branches.',
    HEAD + 'reg_branches.',
    HEAD + 'map_cls_branches.',
    HEAD + 'map_reg_branches.',
    HEAD + 'traj_branches.',
    HEAD + 'traj_cls_branches.',
    HEAD + 'ego_query.',
    HEAD + 'motion_mode_query.',
    HEAD + 'ego_fut_decoder.',
)


@pytest.mark.parametrize(
    'key, group',
    [
        ('img_backbone.layer1.0.bn1.running_var', 'img_backbone'),
        ('img_neck.fpn_convs.0.conv.weight', 'img_neck'),
        ('pts_bbox_head.bev_embedding.weight', 'bev_embedding'),
        ('pts_bbox_head.positional_encoding.row_embed.weight',
         'positional_encoding'),
        ('pts_bbox_head.transformer.level_embeds', 'level_embeds'),
        ('pts_bbox_head.transformer.cams_embeds', 'cams_embeds'),
        ('pts_bbox_head.transformer.can_bus_mlp.norm.bias', 'can_bus_mlp'),
        ('pts_bbox_head.transformer.encoder.layers.2.norms.0.weight',
         'encoder'),
        # Whole names match only themselves or their children.
        ('pts_bbox_head.transformer.level_embeds_extra', None),
        ('pts_bbox_head.transformer.decoder.layers.0.norms.0.weight', None),
        ('paver_head.mask_token', None),
        ('module.img_backbone.conv1.weight', None),  # strip DDP first
    ])
def test_group_of(key, group):
    assert group_of(key) == group
    assert is_transferable(key) == (group is not None)
    assert group is None or group in GROUP_NAMES


def test_never_transferred_prefixes_are_outside_every_group():
    for prefix in NEVER_TRANSFERRED:
        assert not is_transferable(prefix + 'weight'), prefix


def test_module_of_names_vad_parts():
    assert module_of('paver_head.mlp.0.weight') == 'paver_head'
    assert module_of('pts_bbox_head.query_embedding.weight') == (
        'pts_bbox_head.query_embedding')
    assert module_of('pts_bbox_head.transformer.decoder.layers.0.x') == (
        'pts_bbox_head.transformer.decoder')


def test_revise_keys_applies_every_pair_in_order_like_mmengine():
    sd = OrderedDict([('module.a', 1), ('b', 2), ('module.module.c', 3)])
    assert list(revise_state_dict(sd, STRIP_DDP_PREFIX).items()) == [
        ('a', 1), ('b', 2), ('module.c', 3)
    ]
    # Pairs apply one after the other: the second sees the first's result.
    revise = [(r'^img_', 'image_'), (r'^image_neck\.', 'neck.'),
              (r'\.weight$', '.w')]
    assert revise_keys(['img_neck.x.weight', 'img_backbone.y', 'z'],
                       revise) == ['neck.x.w', 'image_backbone.y', 'z']

    # The same names as mmengine's own revise_keys loop gives.
    from mmengine.runner.checkpoint import _load_checkpoint_to_model

    class _Names(torch.nn.Module):

        def __init__(self):
            super().__init__()
            self.neck = torch.nn.Module()
            self.neck.x = torch.nn.Linear(1, 1, bias=False)

    model = _Names()
    ckpt = dict(state_dict={'img_neck.x.weight': torch.ones(1, 1)})
    _load_checkpoint_to_model(model, ckpt, revise_keys=revise[:2])
    assert torch.equal(model.neck.x.weight, torch.ones(1, 1))
    assert revise_keys(['img_neck.x.weight'], revise[:2]) == ['neck.x.weight']


@pytest.mark.parametrize('name, tensors, params',
                         [('vad-tiny', 411, 29_326_325),
                          ('vad-base', 499, None)])
def test_counts_and_round_trip(name, tensors, params):
    spec = TARGETS[name].spec
    keys = expected_keys(spec)
    assert len(keys) == tensors
    if params is not None:
        numel = 0
        for shape in keys.values():
            n = 1
            for d in shape:
                n *= d
            numel += n
        assert numel == params
    assert infer_spec(keys) == spec


def test_shapes_follow_every_number():
    spec = EncoderSpec(
        bev_h=50,
        bev_w=40,
        num_layers=2,
        num_levels=2,
        backbone_out_indices=(2, 3),
        embed_dims=128,
        ffn_dims=300,
        num_cams=5,
        can_bus_norm=False)
    keys = expected_keys(spec)
    assert keys['pts_bbox_head.bev_embedding.weight'] == (2000, 128)
    assert keys['pts_bbox_head.positional_encoding.col_embed.weight'] == (40,
                                                                          64)
    assert keys['pts_bbox_head.transformer.cams_embeds'] == (5, 128)
    assert keys['img_neck.lateral_convs.1.conv.weight'] == (128, 2048, 1, 1)
    layer = 'pts_bbox_head.transformer.encoder.layers.1.'
    assert keys[layer + 'ffns.0.layers.0.0.weight'] == (300, 128)
    # 8 heads x 2 levels x 8 points x 2 coordinates.
    assert keys[layer + 'attentions.1.deformable_attention.'
                'sampling_offsets.weight'] == (256, 128)
    assert 'pts_bbox_head.transformer.can_bus_mlp.norm.weight' not in keys
    assert not any('layers.2.' in k for k in keys)
    assert infer_spec(keys) == spec


def test_refusals_name_the_number():
    with pytest.raises(ValueError, match='ResNet depth 34'):
        expected_keys(EncoderSpec(100, 100, 3, 1, (3, ), depth=34))
    with pytest.raises(ValueError, match='1 FPN outputs for 3 backbone'):
        expected_keys(EncoderSpec(100, 100, 3, 1, (1, 2, 3)))
    with pytest.raises(KeyError, match='pts_bbox_head'):
        spec_from_model_cfg(dict(img_backbone=dict()))
    assert infer_spec({'img_backbone.conv1.weight': (64, 3, 7, 7)}) is None


def _keys_without(spec, fragment):
    """The spec's key shapes, those whose name holds ``fragment`` left
    out."""
    return {k: s for k, s in expected_keys(spec).items() if fragment not in k}


def test_bev_size_without_the_positional_encoding():
    """Without row/col embeddings the BEV size is read from a square
    bev_embedding ((H * W, C)); a non-square one cannot be read."""
    square = TARGETS['vad-tiny'].spec  # 100 x 100
    keys = _keys_without(square, 'positional_encoding')
    assert keys['pts_bbox_head.bev_embedding.weight'] == (10000, 256)
    assert infer_spec(keys) == square
    # One of the two embeddings alone is not read either.
    no_col = {
        k: s
        for k, s in expected_keys(square).items() if 'col_embed' not in k
    }
    assert infer_spec(no_col) == square
    wide = EncoderSpec(50, 40, 3, 1, (3, ))
    assert infer_spec(_keys_without(wide, 'positional_encoding')) is None


def test_numbers_the_shapes_do_not_state():
    """Without the backbone's layer3 the ResNet depth is 50; without encoder
    layers there are 0; a lateral conv fed by a channel count no ResNet
    stage has reads as stage -1 (unknown), never a real stage."""
    spec = TARGETS['vad-tiny'].spec
    head_only = _keys_without(spec, 'img_backbone.')
    assert infer_spec(head_only).depth == 50
    # Without bev_embedding (the BEV size from the positional encoding) the
    # channel count is 256.
    assert infer_spec(_keys_without(spec, 'bev_embedding')).embed_dims == 256
    no_layers = {k: s for k, s in head_only.items() if '.layers.' not in k}
    assert infer_spec(no_layers).num_layers == 0
    odd = dict(expected_keys(spec))
    odd['img_neck.lateral_convs.0.conv.weight'] = (256, 300, 1, 1)
    assert infer_spec(odd).backbone_out_indices == (-1, )
    # 4096 = 256 x 2^4 would be a fifth stage, which a ResNet lacks.
    odd['img_neck.lateral_convs.0.conv.weight'] = (256, 4096, 1, 1)
    assert infer_spec(odd).backbone_out_indices == (-1, )


def test_spec_from_a_vad_style_config():
    """VAD's configs state bev_h/bev_w on the head (no bev_grid)."""
    layer = dict(
        attn_cfgs=[
            dict(num_points=4),
            dict(deformable_attention=dict(num_points=8, num_heads=8))
        ],
        feedforward_channels=512)
    cfg = dict(
        img_backbone=dict(depth=50, out_indices=(3, )),
        img_neck=dict(num_outs=1),
        pts_bbox_head=dict(
            bev_h=100,
            bev_w=100,
            embed_dims=256,
            transformer=dict(
                encoder=dict(num_layers=3, transformerlayers=layer))))
    assert spec_from_model_cfg(cfg) == TARGETS['vad-tiny'].spec
    # Per-layer configs (a list): the first layer's numbers are read.
    enc = cfg['pts_bbox_head']['transformer']['encoder']
    enc['transformerlayers'] = [layer, dict(layer, feedforward_channels=64)]
    assert spec_from_model_cfg(cfg) == TARGETS['vad-tiny'].spec
    enc['transformerlayers'] = layer
    # Only the temporal self-attention stated: the spatial cross-attention
    # has BEVFormer's defaults (8 heads, 8 points); no attention stated:
    # the temporal one's too (4 points).
    enc['transformerlayers'] = dict(layer, attn_cfgs=[dict(num_points=2)])
    assert spec_from_model_cfg(cfg) == dataclasses.replace(
        TARGETS['vad-tiny'].spec, tsa_points=2)
    enc['transformerlayers'] = dict(layer, attn_cfgs=[])
    assert spec_from_model_cfg(cfg) == TARGETS['vad-tiny'].spec
    enc['transformerlayers'] = layer
    # Without feedforward_channels the FFN is twice the embedding, as in
    # VAD's configs (_ffn_dim_ = 2 * _dim_); without a depth, ResNet-50.
    del layer['feedforward_channels'], cfg['img_backbone']['depth']
    cfg['pts_bbox_head']['embed_dims'] = 128
    spec = spec_from_model_cfg(cfg)
    assert (spec.embed_dims, spec.ffn_dims, spec.depth) == (128, 256, 50)
    # A head stating neither embed_dims nor in_channels: BEVFormer's 256.
    del cfg['pts_bbox_head']['embed_dims']
    assert spec_from_model_cfg(cfg).embed_dims == 256


def test_compare_kinds_and_orders():
    expected = OrderedDict([('a', (2, )), ('b', (3, )), ('c', (4, ))])
    found = OrderedDict([('z', (1, )), ('c', (5, )), ('a', [2])])
    out = compare(found, expected)
    assert out == dict(
        missing=[('b', (3, ))],
        unexpected=[('z', (1, ))],
        mismatched=[('c', ((5, ), (4, )))],
        matched=[('a', (2, ))])
    assert has_problems(out)
    assert not has_problems(compare(expected, expected))


def test_non_finite_counts_and_skips_integers():
    t = torch.zeros(4)
    t[0], t[1] = float('nan'), float('-inf')
    big = torch.full((2, ), 3e38)  # the sum overflows, the values do not
    out = non_finite(dict(t=t, i=torch.ones(3, dtype=torch.long), big=big))
    assert out == [('t', '1 NaN, 1 inf of 4 values')]


def test_format_problems_default_and_custom_labels():
    problems = dict(
        missing=[('m', (2, 3))],
        unexpected=[],
        mismatched=[(f'k{i}', ((1, ), (2, ))) for i in range(3)],
        non_finite=[('n', '1 NaN, 0 inf of 4 values')])
    text = format_problems(problems, limit=2)
    assert text.splitlines() == [
        '1 missing key(s):', '  m: shape [2, 3]', '3 mismatched key(s):',
        '  k0: shape [1], expected [2]', '  k1: shape [1], expected [2]',
        '  ... and 1 more', '1 non-finite key(s):',
        '  n: 1 NaN, 0 inf of 4 values'
    ]
    text = format_problems(
        problems,
        titles=dict(mismatched='differ'),
        found='checkpoint',
        expected='model',
        shape_prefix='')
    assert text.splitlines()[:2] == [
        'differ:', '  k0: checkpoint [1], model [2]'
    ]
    assert 'missing' not in text  # kinds without a title are left out
    # 20 keys listed by default: exactly 20 all, 21 the last counted.
    for n, last in ((20, '  k19: shape [1]'), (21, '  ... and 1 more')):
        lines = format_problems(
            dict(unexpected=[(f'k{i}', (1, ))
                             for i in range(n)])).splitlines()
        assert (len(lines), lines[-1]) == (21 + (n > 20), last), n


def test_group_table_and_its_ascii_table():
    table = group_table([('img_neck.x', (256, 3)), ('img_neck.y', (2, )),
                         ('pts_bbox_head.transformer.cams_embeds', (6, 4)),
                         ('paver_head.z', (10, ))])
    # Every group has a row, in schema order; 'other' only when used.
    assert list(table) == [
        'img_backbone', 'img_neck', 'bev_embedding', 'positional_encoding',
        'level_embeds', 'cams_embeds', 'can_bus_mlp', 'encoder', 'other'
    ]
    assert (table['img_neck'], table['cams_embeds'],
            table['other']) == ((2, 770), (1, 24), (1, 10))
    assert table['encoder'] == (0, 0)
    assert 'other' not in group_table([('img_neck.x', (1, ))])
    table = OrderedDict(
        (g, table[g]) for g in ('img_neck', 'cams_embeds', 'other'))
    text = format_table(('group', 'tensors', 'parameters'),
                        [(g, n, p) for g, (n, p) in table.items()],
                        total=True)
    lines = text.splitlines()
    assert re.fullmatch(r'\| group\s+\| tensors \| parameters \|', lines[1])
    assert re.fullmatch(r'\| img_neck\s+\|\s+2 \|\s+770 \|', lines[3])
    assert re.fullmatch(r'\| total\s+\|\s+4 \|\s+804 \|', lines[-2])
    assert lines[-3].startswith('+-')  # the total row sits under a rule


def test_format_table_prints_any_rows():
    lines = format_table(('field', 'verdict'),
                         [('bev_h', 'ok'), ('img_norm', None)]).splitlines()
    assert re.fullmatch(r'\| field\s+\| verdict \|', lines[1])
    assert re.fullmatch(r'\| img_norm \| None\s+\|', lines[4])
