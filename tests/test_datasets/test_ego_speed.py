"""The shared ego-speed rules: first usable source, one rule per bad value."""
import numpy as np
import pytest

from projects.paver.datasets.ego_speed import (assign_speed, pose_speed,
                                               speed_problem)


def _pose(t, x):
    mat = np.eye(4)
    mat[0, 3] = x
    return dict(timestamp=t, ego2global=mat)


@pytest.mark.parametrize('value, reason', [(float('nan'), 'not finite'),
                                           (-5.0, 'negative'),
                                           (80.0, 'implausible'), (7.5, '')])
def test_speed_problem(value, reason):
    assert reason in speed_problem(value, 50.0)
    assert (speed_problem(value, 50.0) == '') == (reason == '')


@pytest.mark.parametrize('value', ['7.5', None, True])
def test_non_numbers_raise(value):
    with pytest.raises(TypeError, match='real number'):
        speed_problem(value, 50.0)


def test_sources_in_order():
    sample, prev, far = _pose(1.0, 3.0), _pose(0.5, 0.0), _pose(-9.0, 0.0)
    assert pose_speed(sample, [prev, None, far], 0.75) == pytest.approx(6.0)
    assign_speed(sample, ('can_bus', 'can_bus (key)', 7.25), [prev], 0.75, 4.0,
                 50.0)
    assert (sample['ego_speed'], sample['speed_source'],
            sample['speed_fallback']) == (7.25, 'can_bus', '')
    assign_speed(sample, ('can_bus', 'can_bus (key)', -1.0), [prev], 0.75, 4.0,
                 50.0)
    assert sample['speed_source'] == 'ego_pose'
    assert sample['speed_fallback'].startswith('can_bus (key) negative')
    assign_speed(sample, None, [far], 0.75, 4.0, 50.0, ('sensor missing', ))
    assert (sample['ego_speed'], sample['speed_source'],
            sample['speed_fallback']) == (4.0, 'default', 'sensor missing')
