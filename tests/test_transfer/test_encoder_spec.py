"""projects.paver.transfer.encoder_spec: shapes from the numbers, and the
numbers back from the shapes."""
import pytest

from projects.paver.transfer import TARGETS
from projects.paver.transfer.encoder_spec import (EncoderSpec, expected_keys,
                                                  infer_spec,
                                                  spec_from_model_cfg)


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
