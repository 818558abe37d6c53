"""LidarEvidenceTransform on the real sweep (local ground, annotated
obstacles), LiDARPoints input, and bad input."""
import numpy as np
import pytest
import torch

from mmdet3d.registry import TRANSFORMS
from mmdet3d.structures.points import LiDARPoints
from projects.paver.datasets.transforms import LidarEvidenceTransform
from projects.paver.ops.evidence_map import build_evidence_map
from projects.paver.ops.return_rules import ReturnRules
from projects.paver.structures import FREE, OCCUPIED, UNKNOWN, BEVGrid

PCR = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)


def _grid(hw):
    return BEVGrid(PCR, hw)


OBSTACLE_LABELS = (0, 1, 2, 3, 4, 9)  # vehicles and barrier


def _in_box(pts, box, margin=0.0):
    """Points inside an mmdet3d LiDAR box (x, y, z_gravity_centre, l, w, h,
    yaw) grown by ``margin`` metres."""
    x, y, z, length, width, height, yaw = box
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    c, s = np.cos(yaw), np.sin(yaw)
    return ((np.abs(c * dx + s * dy) <= length / 2 + margin)
            & (np.abs(-s * dx + c * dy) <= width / 2 + margin)
            & (np.abs(pts[:, 2] - z) <= height / 2 + margin))


def _cells(pts, hw):
    h, w = hw
    col = np.floor((pts[:, 0] - PCR[0]) / (PCR[3] - PCR[0]) * w).astype(int)
    row = np.floor((pts[:, 1] - PCR[1]) / (PCR[4] - PCR[1]) * h).astype(int)
    return row, col, (col >= 0) & (col < w) & (row >= 0) & (row < h)


@pytest.mark.parametrize('hw', [(100, 100), (200, 200)])
def test_real_sweep_road_free_obstacles_occupied(nuscenes_demo_sweep,
                                                 nuscenes_demo_info, hw):
    pts = nuscenes_demo_sweep
    instances = nuscenes_demo_info['data_list'][0]['instances']
    t = LidarEvidenceTransform(bev_grid=_grid(hw))
    out = t(dict(points=LiDARPoints(torch.from_numpy(pts), points_dim=5)))
    emap = out['evidence_map']
    assert emap.shape == hw and emap.dtype == np.uint8
    assert BEVGrid.build(out['bev_grid']) == _grid(hw)
    row, col, inside = _cells(pts, hw)

    # The sloped road ahead: rings 18-20, x in [-8, 5], y in [12, 22] lie
    # 0.3-0.5 m above the ground under the car; none of their cells may be
    # OCCUPIED, except cells shared with returns of an annotated object
    # (a truck, pedestrians and a barrier stand in that window).
    near_object = np.zeros(len(pts), bool)
    for ins in instances:
        near_object |= _in_box(pts, ins['bbox_3d'], margin=0.5)
    object_cells = set(
        zip(row[near_object & inside], col[near_object & inside]))
    road = ((pts[:, 4] >= 18) & (pts[:, 4] <= 20) & (pts[:, 0] >= -8)
            & (pts[:, 0] <= 5) & (pts[:, 1] >= 12) & (pts[:, 1] <= 22)
            & inside & ~near_object)
    road_cells = set(zip(row[road], col[road])) - object_cells
    assert len(road_cells) > 0.8 * (84 if hw[0] == 100 else 163)
    assert all(emap[r, c] != OCCUPIED for r, c in road_cells)
    assert all(emap[r, c] == FREE for r, c in road_cells)

    # Every annotated vehicle / barrier in the grid with >= 3 returns inside
    # its box has an OCCUPIED cell among the cells of those returns. (With
    # 1-2 returns a 1.1 m barrier at 29 m may be seen only ~0.3 m up.)
    checked = 0
    for ins in instances:
        if ins['bbox_label_3d'] not in OBSTACLE_LABELS:
            continue
        m = _in_box(pts, ins['bbox_3d']) & inside
        if m.sum() < 3:
            continue
        checked += 1
        assert (emap[row[m], col[m]] == OCCUPIED).any(), ins['bbox_3d']
    assert checked >= 14

    # The truck's shadow stays UNKNOWN: its near face spans x / y from
    # -0.58 to -0.31 at y = 10 m and its side runs to y = 20 m; behind it,
    # y in (21, 29) m, x / y in (-0.5, -0.2), nothing is seen (returns
    # over its 3.6 m roof are overhang-high and dropped).
    xx, yy = np.meshgrid(PCR[0] + (np.arange(hw[1]) + 0.5) * 30 / hw[1],
                         PCR[1] + (np.arange(hw[0]) + 0.5) * 60 / hw[0])
    shadow = (yy > 21) & (yy < 29) & (xx / yy > -0.5) & (xx / yy < -0.2)
    assert shadow.sum() > 300 * (hw[0] // 100)**2
    assert (emap[shadow] == UNKNOWN).all()
    # overall: mostly FREE, a few % OCCUPIED, some UNKNOWN
    share = np.bincount(emap.ravel(), minlength=3) / emap.size
    assert share[FREE] > 0.7 and 0.01 < share[OCCUPIED] < 0.1
    assert share[UNKNOWN] > 0.05


def test_transform_matches_the_op_for_each_input_type(nuscenes_demo_sweep):
    t = TRANSFORMS.build(
        dict(
            type='LidarEvidenceTransform',
            bev_grid=dict(point_cloud_range=list(PCR), bev_hw=(50, 40))))
    ref = build_evidence_map(nuscenes_demo_sweep[:, :3], _grid((50, 40)))
    for points in (nuscenes_demo_sweep, torch.from_numpy(nuscenes_demo_sweep),
                   LiDARPoints(
                       torch.from_numpy(nuscenes_demo_sweep),
                       points_dim=5), nuscenes_demo_sweep.astype(np.float64)):
        out = t(dict(points=points))['evidence_map']
        np.testing.assert_array_equal(out, ref)
    assert 'bev_hw=(50, 40)' in repr(t) and 'obstacle_height=0.3' in repr(t)


def test_rules_and_sensor_origin_reach_the_op(nuscenes_demo_sweep):
    rules = dict(obstacle_height=0.2, min_range=3.0)
    t = TRANSFORMS.build(
        dict(
            type='LidarEvidenceTransform',
            bev_grid=_grid((100, 100)),
            sensor_origin=(0.5, -0.5),
            rules=rules))
    assert t.rules == ReturnRules(**rules)
    ref = build_evidence_map(
        nuscenes_demo_sweep,
        _grid((100, 100)),
        sensor_origin=(0.5, -0.5),
        rules=rules)
    out = t(dict(points=nuscenes_demo_sweep))['evidence_map']
    np.testing.assert_array_equal(out, ref)
    default = LidarEvidenceTransform(_grid(
        (100, 100)))(dict(points=nuscenes_demo_sweep))['evidence_map']
    assert (out != default).any()
    with pytest.raises(ValueError, match='obstacle_height'):
        LidarEvidenceTransform(_grid((10, 10)), rules=dict(obstacle_height=9.))


@pytest.mark.parametrize(
    'points',
    [
        np.zeros((0, 5), np.float32),
        np.array([[0.3, 0.4, -0.3, 1, 0], [0.0, 0.0, 0.0, 0, 0],
                  [0.5, 2.5, -0.9, 3, 5]], np.float32),  # roof, zero, bonnet
        np.array([[np.nan, 8.0, -1.8, 0, 0], [np.inf, 3.0, -1.5, 0, 0],
                  [5.0, -np.inf, -1.0, 0, 0]], np.float32),
    ])
def test_bad_input_all_unknown(points):
    t = LidarEvidenceTransform(bev_grid=_grid((200, 200)))
    emap = t(dict(points=LiDARPoints(torch.from_numpy(points),
                                     points_dim=5)))['evidence_map']
    assert emap.shape == (200, 200) and (emap == UNKNOWN).all()


def test_missing_points_and_bad_shapes():
    t = LidarEvidenceTransform(_grid((100, 100)))
    with pytest.raises(KeyError, match='points'):
        t(dict())
    with pytest.raises(ValueError, match='points'):
        t(dict(points=np.zeros((5, 2))))
    with pytest.raises(ValueError, match='bev_hw'):
        LidarEvidenceTransform(dict(point_cloud_range=PCR, bev_hw=(0, 100)))
    with pytest.raises(TypeError, match='bev_grid'):
        LidarEvidenceTransform()  # no default grid


def test_points_of_exactly_three_columns_are_read():
    from projects.paver.datasets.transforms.lidar_evidence_transform import \
        points_to_numpy
    xyz = np.arange(15, dtype=np.float32).reshape(5, 3)
    np.testing.assert_array_equal(points_to_numpy(xyz), xyz)
    with pytest.raises(ValueError, match=r'got shape \(5, 2\)'):
        points_to_numpy(xyz[:, :2])
    # No points, of any layout: (0, 3) float32.
    for empty in ([], np.zeros((0, 5)), torch.zeros(0, 4,
                                                    dtype=torch.float64)):
        out = points_to_numpy(empty)
        assert (out.shape, out.dtype) == ((0, 3), np.float32)
    one = points_to_numpy(np.ones((1, 3), np.float64))
    assert (one.shape, one.dtype) == ((1, 3), np.float64)  # its own dtype
