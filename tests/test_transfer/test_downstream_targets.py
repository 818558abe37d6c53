"""projects.paver.transfer.downstream_targets: one declarative entry per
downstream model."""
import dataclasses

import pytest

from projects.paver.transfer import downstream_targets as dt
from projects.paver.transfer.encoder_spec import expected_keys


def test_entries_are_frozen_and_named_by_their_key():
    for name, target in dt.TARGETS.items():
        assert target.name == name and target.repo and target.config
        with pytest.raises(dataclasses.FrozenInstanceError):
            target.name = 'other'
    assert dt.get_target('vad-base') is dt.TARGETS['vad-base']
    with pytest.raises(KeyError, match=r"'vad-huge'.*'vad-tiny'"):
        dt.get_target('vad-huge')


def test_key_map_renames_the_downstream_names():
    tiny = dt.TARGETS['vad-tiny']
    assert tiny.key_map == () and list(tiny.expected_keys()) == list(
        expected_keys(tiny.spec))
    renamed = dataclasses.replace(
        tiny,
        name='renamed',
        key_map=(('pts_bbox_head.transformer.encoder.', 'bev_encoder.'),
                 ('img_', 'image_')))
    keys = renamed.expected_keys()
    assert len(keys) == 411
    assert keys['bev_encoder.layers.0.norms.0.weight'] == (256, )
    assert 'image_backbone.conv1.weight' in keys
    assert 'pts_bbox_head.bev_embedding.weight' in keys  # no pair matched
    assert renamed.downstream_key('img_neck.x') == 'image_neck.x'


def test_closest_target_counts_a_shared_spec_once(monkeypatch):
    """A second name for VAD-Tiny's encoder (as GenAD's) must not make a
    damaged Tiny checkpoint ambiguous."""
    tiny = dt.TARGETS['vad-tiny']
    damaged = dataclasses.replace(tiny.spec, num_layers=2)
    assert dt.target_of(damaged) is None
    assert dt.closest_target(damaged) == 'vad-tiny'
    targets = dict(dt.TARGETS)
    targets['tiny-alias'] = dataclasses.replace(tiny, name='tiny-alias')
    monkeypatch.setattr(dt, 'TARGETS', targets)
    assert dt.target_of(tiny.spec) == 'vad-tiny'
    assert dt.closest_target(damaged) == 'vad-tiny'
    assert dt.closest_target(None) is None
