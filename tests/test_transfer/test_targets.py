"""projects.paver.transfer.targets: one declarative entry per downstream
model, and the one rule that picks a target."""
import dataclasses

import pytest

from projects.paver.transfer import targets as tg
from projects.paver.transfer.encoder_keys import expected_keys


def test_entries_are_frozen_and_named_by_their_key():
    assert list(tg.TARGETS) == [
        'vad-tiny', 'vad-base', 'genad', 'uniad-tiny-b2d', 'vad-base-b2d'
    ]
    for name, target in tg.TARGETS.items():
        assert target.name == name and target.repo and target.config
        with pytest.raises(dataclasses.FrozenInstanceError):
            target.name = 'other'


def test_revise_keys_rename_the_downstream_names():
    tiny = tg.TARGETS['vad-tiny']
    assert tiny.revise_keys == () and list(tiny.expected_keys()) == list(
        expected_keys(tiny.spec))
    renamed = dataclasses.replace(
        tiny,
        name='renamed',
        revise_keys=((r'^pts_bbox_head\.transformer\.encoder\.',
                      'bev_encoder.'), (r'^img_', 'image_')))
    keys = renamed.expected_keys()
    assert len(keys) == 411
    assert keys['bev_encoder.layers.0.norms.0.weight'] == (256, )
    assert 'image_backbone.conv1.weight' in keys
    assert 'pts_bbox_head.bev_embedding.weight' in keys  # no pair matched
    names = renamed.paver_names()
    assert names['image_neck.fpn_convs.0.conv.weight'] == (
        'img_neck.fpn_convs.0.conv.weight')
    assert names['bev_encoder.layers.2.norms.2.bias'] == (
        'pts_bbox_head.transformer.encoder.layers.2.norms.2.bias')


def test_nearest_target_counts_a_shared_spec_once(monkeypatch):
    """A second name for VAD-Tiny's encoder (as GenAD's) must not make a
    damaged Tiny checkpoint ambiguous."""
    tiny = tg.TARGETS['vad-tiny']
    damaged = dataclasses.replace(tiny.spec, num_layers=2)
    assert tg.find_target(damaged) is None
    assert tg.find_target(damaged, nearest=True) == 'vad-tiny'
    targets = dict(tg.TARGETS)
    targets['tiny-alias'] = dataclasses.replace(tiny, name='tiny-alias')
    monkeypatch.setattr(tg, 'TARGETS', targets)
    assert tg.find_target(tiny.spec) == 'vad-tiny'
    assert tg.find_target(damaged, nearest=True) == 'vad-tiny'
    assert tg.find_target(None, nearest=True) is None


def test_a_shared_encoder_goes_by_name_then_config_then_contract():
    base = tg.TARGETS['vad-base'].spec
    assert tg.find_target(base) == 'vad-base'  # the first
    assert tg.find_target(base, name='vad-base-b2d') == 'vad-base-b2d'
    assert tg.find_target(base, name='vad-tiny') == 'vad-base'  # not base's
    assert tg.find_target(
        base, config='/x/adzoo/vad/configs/VAD/VAD_base_e2e_b2d.py') == (
            'vad-base-b2d')
    b2d = tg.TARGETS['vad-base-b2d'].contract()
    assert tg.find_target(base, contract=b2d) == 'vad-base-b2d'
    nus = tg.TARGETS['vad-base'].contract()
    assert tg.find_target(base, contract=nus) == 'vad-base'
    # A tie (every input row unknown) keeps the first.
    unknown = dict(nus, camera_order=None, point_cloud_range=None)
    assert tg.find_target(base, contract=unknown) == 'vad-base'
    # 200 x 200 with 2 levels: only VAD-Base's BEV size, so its targets.
    odd = dataclasses.replace(base, num_levels=2)
    assert tg.find_target(
        odd, name='vad-base-b2d', nearest=True) == 'vad-base-b2d'
    assert tg.find_target(odd) is None
