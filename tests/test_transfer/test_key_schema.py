"""projects.paver.transfer.key_schema: which keys are the encoder."""
from collections import OrderedDict

import pytest

from projects.paver.structures import VAD_CAMERA_ORDER
from projects.paver.transfer.key_schema import (CAMERA_ORDER, GROUP_NAMES,
                                                NEVER_TRANSFERRED, group_of,
                                                is_transferable, module_of,
                                                strip_module_prefix)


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


def test_strip_module_prefix_and_camera_order():
    sd = OrderedDict([('module.a', 1), ('b', 2), ('module.module.c', 3)])
    assert list(strip_module_prefix(sd).items()) == [('a', 1), ('b', 2),
                                                     ('module.c', 3)]
    assert CAMERA_ORDER is VAD_CAMERA_ORDER
