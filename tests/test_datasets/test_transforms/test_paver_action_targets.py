"""PaverActionTargets: ratios on a hand-built map, range borders, invalid
entries, the corridor mask, and the whole target step on the real frame."""
import glob
import os.path as osp
import warnings

import numpy as np
import pytest

from mmdet3d.registry import TRANSFORMS
from projects.paver.datasets.transforms import (ActionSampler,
                                                LidarEvidenceTransform,
                                                PaverActionTargets)
from projects.paver.structures import FREE, OCCUPIED, UNKNOWN, BEVGrid

# 10 x 10 grid over x [0, 10), y [0, 20): 1 m x 2 m cells.
PCR = (0.0, 0.0, -2.0, 10.0, 20.0, 2.0)
GRID = BEVGrid(PCR, (10, 10))
VAD_GRID = BEVGrid((-15.0, -30.0, -2.0, 15.0, 30.0, 2.0), (100, 100))


def _map():
    e = np.full((10, 10), FREE, np.uint8)
    e[2, 3] = OCCUPIED  # x in [3, 4), y in [4, 6)
    e[3, 3] = UNKNOWN  # y in [6, 8)
    e[2, 4] = UNKNOWN
    return e


def _run(centers, headings, offsets=(-1.0, 0.0, 1.0), emap=None):
    t = PaverActionTargets(bev_grid=GRID, lateral_offsets=offsets)
    return t(
        dict(
            evidence_map=_map() if emap is None else emap,
            action_centers=np.asarray(centers, np.float32),
            action_headings=np.asarray(headings, np.float32)))


def test_targets_on_a_hand_built_map():
    # heading 0 (LiDAR +x): left normal is +y, queries at y -1 / 0 / +1;
    # heading pi/2 (+y): left normal is -x.
    out = _run([[[3.5, 5.0], [3.5, 6.5]], [[4.5, 5.0], [8.5, 19.5]]],
               [[0.0, 0.0], [np.pi / 2, np.pi / 2]])
    q = out['query_points']
    np.testing.assert_allclose(
        q[0, 0], [[3.5, 4.0], [3.5, 5.0], [3.5, 6.0]], atol=1e-6)
    np.testing.assert_allclose(
        q[1, 0], [[5.5, 5.0], [4.5, 5.0], [3.5, 5.0]], atol=1e-6)
    # (0,0): cells (2,3) (2,3) (3,3): 2 occupied, 1 unknown
    # (0,1): y 5.5 / 6.5 / 7.5 -> cells (2,3) (3,3) (3,3)
    # (1,0): x 5.5 / 4.5 / 3.5 at y 5 -> cells (2,5) (2,4) (2,3)
    # (1,1): y 19.5 in range for all, x 9.5 / 8.5 / 7.5
    np.testing.assert_allclose(out['risk_target'],
                               [[2 / 3, 1 / 3], [1 / 3, 0.0]])
    np.testing.assert_allclose(out['unknown_target'],
                               [[1 / 3, 2 / 3], [1 / 3, 0.0]])
    assert out['target_valid'].all()
    corridor = np.zeros((10, 10), bool)
    for r, c in [(2, 3), (3, 3), (2, 5), (2, 4), (9, 9), (9, 8), (9, 7)]:
        corridor[r, c] = True
    np.testing.assert_array_equal(out['corridor_mask'], corridor)
    assert out['risk_target'].dtype == np.float32
    assert out['query_points'].dtype == np.float32
    assert out['target_valid'].dtype == bool
    assert BEVGrid.build(out['bev_grid']) == GRID


def test_grid_of_the_map_must_be_the_targets_grid():
    t = PaverActionTargets(bev_grid=GRID)
    inputs = dict(
        action_centers=np.zeros((1, 1, 2), np.float32),
        action_headings=np.zeros((1, 1), np.float32))
    # The evidence step's grid (results['bev_grid']) differs: say how.
    other = BEVGrid((0.0, 0.0, -2.0, 10.0, 40.0, 2.0), (10, 10))
    with pytest.raises(ValueError, match='point_cloud_range'):
        t(dict(inputs, evidence_map=_map(), bev_grid=other.to_dict()))
    # A map of another shape than the grid's.
    with pytest.raises(ValueError, match=r'\(10, 10\)'):
        t(dict(inputs, evidence_map=np.zeros((10, 20), np.uint8)))


def test_query_on_the_range_border_and_dropped_queries():
    # x = x_min is inside (cell 0); x = x_max and y = y_max are outside.
    out = _run([[[0.0, 1.0], [10.0, 1.0], [5.0, 20.0], [5.0, 19.0]]],
               [[np.pi / 2, np.pi / 2, 0.0, 0.0]],
               offsets=(0.0, 0.5))
    # (0,0): x 0 (in) and -0.5 (out) -> one query, FREE
    # (0,1): x 10 (out) and 9.5 (in): left of +y is -x
    # (0,2): y 20 (out) and 20.5 (out) -> invalid
    # (0,3): y 19 and 19.5 both in
    np.testing.assert_array_equal(out['target_valid'],
                                  [[True, True, False, True]])
    mask = out['corridor_mask']
    assert mask[0, 0] and mask[0, 9] and mask[9, 5]
    assert mask.sum() == 3
    # shares count the in-range queries only: 1 of 1 here, not 1 of 2
    e = _map()
    e[0, 9] = UNKNOWN
    out = _run([[[10.0, 1.0]]], [[np.pi / 2]], offsets=(0.0, 0.5), emap=e)
    assert out['unknown_target'][0, 0] == 1.0


def test_all_queries_out_of_range_is_invalid_and_finite():
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no 0 / 0 on the way
        out = _run([[[-5.0, -5.0], [50.0, 3.0], [np.nan, 1.0]]],
                   [[0.0, 0.0, 0.0]])
    assert not out['target_valid'].any()
    assert np.isfinite(out['risk_target']).all()
    assert np.isfinite(out['unknown_target']).all()
    assert (out['risk_target'] == 0).all() and (out['unknown_target']
                                                == 0).all()
    assert not out['corridor_mask'].any()


def test_default_offsets_span_the_ego_width():
    t = TRANSFORMS.build(dict(type='PaverActionTargets', bev_grid=GRID))
    np.testing.assert_allclose(t.lateral_offsets,
                               [-0.865, -0.4325, 0.0, 0.4325, 0.865])
    assert 'lateral_offsets' in repr(t) and 'bev_hw=(10, 10)' in repr(t)
    # One query is the centre line, not the left edge linspace starts at.
    one = PaverActionTargets(bev_grid=GRID, num_queries=1)
    assert one.lateral_offsets == (0.0, )
    for bad in ([], [0.0, float('nan')]):
        with pytest.raises(ValueError, match='finite and non-empty'):
            PaverActionTargets(bev_grid=GRID, lateral_offsets=bad)
    with pytest.raises(ValueError, match='num_queries >= 1'):
        PaverActionTargets(bev_grid=GRID, num_queries=0)
    # Any width >= 0 m; 0 puts every query on the centre line.
    assert PaverActionTargets(
        bev_grid=GRID, num_queries=3,
        ego_width=0.5).lateral_offsets == (-0.25, 0.0, 0.25)
    assert PaverActionTargets(
        bev_grid=GRID, num_queries=3,
        ego_width=0.0).lateral_offsets == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='ego_width >= 0, got 3, -0.5'):
        PaverActionTargets(bev_grid=GRID, num_queries=3, ego_width=-0.5)
    with pytest.raises(TypeError, match='bev_grid'):
        PaverActionTargets()  # no default grid
    inputs = dict(
        evidence_map=np.zeros((10, 10), np.uint8),
        action_centers=np.zeros((1, 1, 2)),
        action_headings=np.zeros((1, 1)))
    for key in inputs:
        with pytest.raises(
                KeyError,
                match=rf"PaverActionTargets needs results\['{key}'\]"):
            t({k: v for k, v in inputs.items() if k != key})
    # (S, T, 2) centres and (S, T) headings: each part of the shape checked.
    for centers, headings in (((1, 2), (1, )), ((1, 1, 3), (1, 1)), ((1, 1, 2),
                                                                     (1, 2))):
        with pytest.raises(ValueError, match=r'must be \(S, T, 2\)'):
            t(
                dict(
                    inputs,
                    action_centers=np.zeros(centers),
                    action_headings=np.zeros(headings)))


def _pipeline(**sampler_kw):
    from mmdet3d.datasets.transforms import LoadPointsFromFile
    return [
        LoadPointsFromFile(coord_type='LIDAR', load_dim=5, use_dim=5),
        LidarEvidenceTransform(VAD_GRID),
        ActionSampler(**sampler_kw),
        PaverActionTargets(VAD_GRID),
    ]


def test_whole_target_step_on_the_real_frame(nuscenes_demo_dir,
                                             nuscenes_demo_info):
    info = nuscenes_demo_info['data_list'][0]
    lidar2ego = np.array(info['lidar_points']['lidar2ego'])
    path, = glob.glob(osp.join(nuscenes_demo_dir, '*LIDAR_TOP*.pcd.bin'))
    # corridor cells in the forward half of the ego frame
    forward = VAD_GRID.forward_mask(lidar2ego)
    coverage = []
    for speed in (5.0, 7.5, 10.0):
        results = dict(
            lidar_points=dict(lidar_path=path),
            token=info['token'],
            ego_speed=speed,
            lidar2ego=lidar2ego)
        for t in _pipeline(seed=0):
            results = t(results)
        assert results['evidence_map'].shape == (100, 100)
        assert results['risk_target'].shape == (12, 6)
        assert results['query_points'].shape == (12, 6, 5, 2)
        for key in ('risk_target', 'unknown_target'):
            v = results[key]
            assert np.isfinite(v).all() and (v >= 0).all() and (v <= 1).all()
        assert results['target_valid'].mean() > 0.9
        mask = results['corridor_mask']
        coverage.append(mask.mean())
        assert forward[mask].all()
        # slot 7 is family (a, w) = (0, 0): it ends ~3 s * v ahead (+y),
        # heading ~ +y (noise: 0.04 rad/s * 3 s = 0.12 rad std)
        straight = results['action_centers'][7, -1]
        assert straight[1] == pytest.approx(3.0 * speed - 0.9, rel=0.3)
        assert abs(results['action_headings'][7, -1] - np.pi / 2) < 0.5
    # paper: about 2.66 % of the cells; ours at 5 / 7.5 / 10 m/s
    assert 0.015 < min(coverage) and max(coverage) < 0.04
    assert np.mean(coverage) == pytest.approx(0.0266, abs=0.005)


def test_empty_sweep_gives_unknown_targets():
    results = dict(
        points=np.zeros((0, 5), np.float32),
        token='t',
        ego_speed=6.0,
        lidar2ego=np.eye(4))
    for t in [
            LidarEvidenceTransform(VAD_GRID),
            ActionSampler(),
            PaverActionTargets(VAD_GRID)
    ]:
        results = t(results)
    assert (results['evidence_map'] == UNKNOWN).all()
    valid = results['target_valid']
    assert valid.any()
    np.testing.assert_array_equal(results['unknown_target'][valid], 1.0)
    np.testing.assert_array_equal(results['risk_target'], 0.0)
