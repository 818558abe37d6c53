"""The target field table and its batch stacking."""
import pytest
import torch
from mmengine.structures import BaseDataElement

from projects.paver.structures.paver_targets import (HEAD_FIELDS,
                                                     TARGET_FIELDS,
                                                     stack_targets)


def _sample(s=3, t=4, hw=(5, 6), seed=0):
    g = torch.Generator().manual_seed(seed)
    sample = BaseDataElement()
    sample.gt_paver = BaseDataElement(
        action_states=torch.randn(s, t, 4, generator=g, dtype=torch.float64),
        action_centers=torch.randn(s, t, 2, generator=g),
        risk_target=torch.rand(s, t, generator=g),
        unknown_target=torch.rand(s, t, generator=g),
        target_valid=torch.ones(s, t, dtype=torch.uint8),
        corridor_mask=torch.rand(*hw, generator=g) > 0.5)
    return sample


def test_stacks_to_batches_with_the_table_dtypes():
    samples = [_sample(seed=0), _sample(seed=1)]
    out = stack_targets(samples)
    assert list(out) == list(HEAD_FIELDS)
    assert out['action_states'].shape == (2, 3, 4, 4)
    assert out['corridor_mask'].shape == (2, 5, 6)
    for field, value in out.items():
        assert value.dtype == TARGET_FIELDS[field], field
    # Values are the samples' own, in order (float64 states cast to 32).
    torch.testing.assert_close(out['risk_target'][1],
                               samples[1].gt_paver.risk_target)
    torch.testing.assert_close(out['action_states'][0],
                               samples[0].gt_paver.action_states.float())
    assert out['target_valid'].all()


def test_errors_name_sample_and_field():
    samples = [_sample(), _sample()]
    del samples[1].gt_paver.risk_target
    with pytest.raises(
            KeyError, match='data sample 1 has no '
            'gt_paver.risk_target'):
        stack_targets(samples)
    with pytest.raises(KeyError, match='no gt_paver'):
        stack_targets([BaseDataElement()])
    with pytest.raises(KeyError, match="unknown fields \\['risk'\\]"):
        stack_targets([_sample()], fields=('risk', ))
    with pytest.raises(
            ValueError, match='gt_paver.corridor_mask shapes '
            'differ'):
        stack_targets([_sample(hw=(5, 6)), _sample(hw=(6, 5))])
    with pytest.raises(ValueError, match='empty batch'):
        stack_targets([])


def test_device_argument():
    """A device moves every stacked field there (the meta device stands in
    for a GPU: a CPU-only machine can still tell it from the CPU); None
    leaves them where the samples are."""
    fields = ('risk_target', 'corridor_mask')
    moved = stack_targets([_sample(), _sample(seed=1)],
                          fields,
                          device=torch.device('meta'))
    assert [moved[f].device.type for f in fields] == ['meta', 'meta']
    assert moved['risk_target'].shape == (2, 3, 4)
    assert moved['corridor_mask'].dtype == TARGET_FIELDS['corridor_mask']
    kept = stack_targets([_sample()], fields)
    assert [kept[f].device.type for f in fields] == ['cpu', 'cpu']
