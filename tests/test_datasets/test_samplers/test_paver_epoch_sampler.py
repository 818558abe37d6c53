"""PaverEpochSampler: epoch-encoded indices and mid-epoch starts."""
import pytest

from projects.paver.datasets.samplers import (PaverEpochSampler,
                                              split_epoch_index)


def test_indices_carry_the_epoch_and_keep_default_order():
    from mmengine.dataset import DefaultSampler
    data = list(range(10))
    ours = PaverEpochSampler(data, shuffle=True, seed=3)
    ref = DefaultSampler(data, shuffle=True, seed=3)
    for epoch in (0, 2):
        ours.set_epoch(epoch)
        ref.set_epoch(epoch)
        got = list(ours)
        assert [split_epoch_index(i, 10) for i in got] == [(epoch, i)
                                                           for i in ref]
    assert len(ours) == 10


def test_start_at_skips_the_seen_samples_once_set():
    sampler = PaverEpochSampler(list(range(8)), shuffle=False, seed=0)
    sampler.set_epoch(1)
    sampler.start_at(5)
    assert list(sampler) == [13, 14, 15] and len(sampler) == 3
    sampler.start_at(0)
    assert list(sampler) == list(range(8, 16))
    with pytest.raises(ValueError, match='outside \\[0, 8\\]'):
        sampler.start_at(9)


def test_split_epoch_index():
    assert split_epoch_index(3, 10) == (0, 3)
    assert split_epoch_index(27, 10) == (2, 7)
    with pytest.raises(IndexError):
        split_epoch_index(-1, 10)
