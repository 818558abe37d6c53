"""ReturnRules: defaults, the kernels' named record, checks, and that
the rules object changes nothing in the evidence map."""
import dataclasses

import numpy as np
import pytest

from projects.paver.ops.evidence_map import (RETURN_OBSTACLE,
                                             build_evidence_map,
                                             classify_returns)
from projects.paver.ops.return_rules import ReturnRules
from projects.paver.structures import BEVGrid

GRID = BEVGrid((-15.0, -30.0, -2.0, 15.0, 30.0, 2.0), (100, 100))


def test_defaults_and_kernel_record():
    rules = ReturnRules()
    assert rules.to_dict() == dict(
        min_range=2.0,
        self_box=(-1.0, -1.8, 1.0, 2.7),
        obstacle_height=0.3,
        max_height=2.0,
        ground_cell=1.0,
        ground_max_slope=0.06,
        ground_margin=10.0)
    # Every field by name, the ground grid's shape added, plain numbers.
    kernel = rules.kernel_rules(80, 50)
    assert kernel._asdict() == dict(
        min_range=2.0,
        self_box=(-1.0, -1.8, 1.0, 2.7),
        obstacle_height=0.3,
        max_height=2.0,
        ground_cell=1.0,
        ground_margin=10.0,
        ground_rows=80,
        ground_cols=50,
        ground_max_slope=0.06)
    assert type(kernel.ground_rows) is int and type(kernel.min_range) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        rules.min_range = 1.0


def test_values_become_floats_and_build_accepts_configs():
    rules = ReturnRules(min_range=1, self_box=[-1, -2, 1, 3], ground_cell=2)
    assert type(rules.min_range) is float and rules.self_box == (-1.0, -2.0,
                                                                 1.0, 3.0)
    assert all(type(b) is float for b in rules.self_box)
    assert type(rules.ground_cell) is float  # fields after the box too
    assert ReturnRules.build(None) == ReturnRules()
    assert ReturnRules.build(rules) is rules
    assert ReturnRules.build(
        dict(obstacle_height=0.25)).obstacle_height == 0.25
    assert 'obstacle_height=0.3' in repr(ReturnRules())
    # A box longer in x than in y is a box.
    assert ReturnRules(self_box=(-1, -1, 3, 2)).self_box == (-1.0, -1.0, 3.0,
                                                             2.0)


@pytest.mark.parametrize(
    'kwargs,match',
    [
        (dict(min_range=-1.0), 'min_range'),
        (dict(self_box=(0.0, 0.0, 1.0)), 'self_box'),
        (dict(self_box=(1.0, 0.0, -1.0, 1.0)), 'self_box'),
        (dict(self_box=(-1.0, 3.0, 1.0, 2.0)), 'self_box'),  # y_min > y_max
        (dict(obstacle_height=2.5), 'max_height'),
        (dict(ground_cell=0.0), 'ground_cell'),
        (dict(ground_max_slope=-0.01), 'ground_max_slope'),
        (dict(ground_margin=-1.0), 'ground_margin'),
        (dict(max_height=float('nan')), 'max_height'),
        (dict(min_range='far'), 'min_range'),
        (dict(ground_margin='wide'),
         'ground_margin'),  # a field after self_box
    ])
def test_bad_rules_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReturnRules(**kwargs)


def test_build_rejects_unknown_fields_and_types():
    with pytest.raises(ValueError, match='obstacle_hieght'):
        ReturnRules.build(dict(obstacle_hieght=0.3))
    with pytest.raises(ValueError, match='ReturnRules.build'):
        ReturnRules.build((2.0, ))


def test_rules_reach_the_kernel(nuscenes_demo_sweep):
    base = build_evidence_map(nuscenes_demo_sweep, GRID)
    np.testing.assert_array_equal(
        build_evidence_map(nuscenes_demo_sweep, GRID, rules=ReturnRules()),
        base)
    np.testing.assert_array_equal(
        build_evidence_map(
            nuscenes_demo_sweep, GRID.to_dict(),
            rules=ReturnRules().to_dict()), base)
    # A lower obstacle threshold makes more obstacles, never fewer.
    _, _, codes, _ = classify_returns(nuscenes_demo_sweep, GRID)
    _, _, low, _ = classify_returns(
        nuscenes_demo_sweep, GRID, rules=dict(obstacle_height=0.15))
    assert (low == RETURN_OBSTACLE).sum() > (codes == RETURN_OBSTACLE).sum()
    assert np.all(low[codes == RETURN_OBSTACLE] == RETURN_OBSTACLE)
