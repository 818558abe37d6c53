"""BEVGrid: the one definition of the BEV grid and its coordinates."""
import numpy as np
import pytest
import torch

from projects.paver.structures import BEVGrid

VAD = ([-15., -30., -2., 15., 30., 2.], (100, 100))


def test_cell_size_centres_and_extent_follow_vad_convention():
    grid = BEVGrid(*VAD)
    assert grid.cell_size == pytest.approx((0.3, 0.6))
    assert grid.num_cells == 10000
    assert grid.extent == (-15., 15., -30., 30.)
    x, y = grid.cell_centers()
    assert x.shape == y.shape == (100, 100)
    # Rows are y (row 0 behind the car), columns are x; nothing flipped.
    assert x[0, 0] == pytest.approx(-14.85) and y[0, 0] == pytest.approx(-29.7)
    assert x[0, 99] == pytest.approx(14.85) and y[99, 0] == pytest.approx(29.7)
    assert np.all(np.diff(x, axis=1) > 0) and np.all(np.diff(y, axis=0) > 0)


def test_cell_units_and_grid_sample_coordinates():
    grid = BEVGrid([-10., -20., -1., 10., 20., 3.], (50, 40))
    u, v = grid.to_cell_units(
        np.array([-10., 0., 9.75]), np.array([-20., 0., 19.6]))
    np.testing.assert_allclose(u, [0., 20., 39.5])
    np.testing.assert_allclose(v, [0., 25., 49.5])
    # grid_sample: the outer edges are -1 and 1; works on tensors too.
    gx, gy = grid.to_grid_sample(
        torch.tensor([-10., 10., 0.]), torch.tensor([-20., 20., 0.]))
    assert isinstance(gx, torch.Tensor)
    torch.testing.assert_close(gx, torch.tensor([-1., 1., 0.]))
    torch.testing.assert_close(gy, torch.tensor([-1., 1., 0.]))
    # A cell centre samples exactly that cell with align_corners=False.
    x, y = grid.cell_centers()
    feat = torch.arange(50 * 40, dtype=torch.float64).view(1, 1, 50, 40)
    gx, gy = grid.to_grid_sample(torch.tensor(x[7, 3]), torch.tensor(y[7, 3]))
    sampled = torch.nn.functional.grid_sample(
        feat, torch.stack([gx, gy]).view(1, 1, 1, 2), align_corners=False)
    assert sampled.item() == feat[0, 0, 7, 3].item()


def test_contains_is_half_open():
    grid = BEVGrid(*VAD)
    inside = grid.contains(
        np.array([-15., 14.999, 15., 0.]), np.array([-30., 29.999, 0., 30.]))
    np.testing.assert_array_equal(inside, [True, True, False, False])


def test_forward_mask_uses_the_given_mount():
    grid = BEVGrid(*VAD)
    # LiDAR +y is ego +x, sensor 0.94 m ahead of the ego origin.
    lidar2ego = np.array([[0., 1., 0., 0.94], [-1., 0., 0., 0.],
                          [0., 0., 1., 1.84], [0., 0., 0., 1.]])
    fwd = grid.forward_mask(lidar2ego)
    _, y = grid.cell_centers()
    np.testing.assert_array_equal(fwd, y + 0.94 > 0)
    assert fwd[:, 0].sum() == 52  # rows 48..99: -29.7 + 0.6 * 48 = -0.9
    with pytest.raises(ValueError, match=r'\(4, 4\)'):
        grid.forward_mask(np.eye(3))


def test_build_compare_and_round_trip():
    grid = BEVGrid(*VAD)
    assert BEVGrid.build(grid) is grid
    assert BEVGrid.build(grid.to_dict()) == grid
    assert grid.to_dict() == dict(point_cloud_range=VAD[0], bev_hw=[100, 100])
    uniad = BEVGrid([-51.2, -51.2, -5., 51.2, 51.2, 3.], (100, 100))
    assert uniad != grid and hash(BEVGrid(*VAD)) == hash(grid)
    diffs = grid.differences(uniad)
    assert len(diffs) == 1 and diffs[0].startswith('point_cloud_range')
    with pytest.raises(
            ValueError,
            match=r'encoder vs targets: bev_hw '
            r'\(100, 100\) != \(200, 200\)'):
        grid.check_equal(
            dict(point_cloud_range=VAD[0], bev_hw=(200, 200)), 'encoder',
            'targets')
    grid.check_equal(BEVGrid(*VAD))  # equal: no error


@pytest.mark.parametrize(
    'pcr, hw, match',
    [
        ([-15., -30., 15., 30.], (100, 100), '6 values|x_min, y_min, z_min'),
        ([15., -30., -2., -15., 30., 2.], (100, 100), 'empty'),
        # Each axis of zero extent alone (the others -1 to 1).
        ([0., -1., -1., 0., 1., 1.], (4, 4), 'empty along an axis'),
        ([-1., 0., -1., 1., 0., 1.], (4, 4), 'empty along an axis'),
        ([-1., -1., 0., 1., 1., 0.], (4, 4), 'empty along an axis'),
        ([-15., -30., -2., 15., 30., 2.], (0, 100), 'positive'),
        ([-15., -30., -2., 15., 30., 2.], (100, 100.5), 'integers'),
    ])
def test_bad_grids_are_refused(pcr, hw, match):
    with pytest.raises(ValueError, match=match):
        BEVGrid(pcr, hw)


def test_edge_grids_are_accepted():
    """Each axis is compared with its own bounds only (a z range taller
    than x and y is fine), and a single row or column is a grid."""
    tall = BEVGrid([-1., -1., -5., 1., 1., 10.], (2, 2))
    assert (tall.z_min, tall.z_max) == (-5.0, 10.0)
    assert BEVGrid([-1., -1., -1., 1., 1., 1.], (1, 3)).bev_hw == (1, 3)
    assert BEVGrid([-1., -1., -1., 1., 1., 1.], (3, 1)).bev_hw == (3, 1)


def test_from_config_reads_the_top_level_bev_grid(tmp_path):
    from mmengine.config import Config
    cfg = dict(bev_grid=dict(point_cloud_range=VAD[0], bev_hw=VAD[1]))
    assert BEVGrid.from_config(cfg) == BEVGrid(*VAD)
    with pytest.raises(KeyError, match='config  has no top-level bev_grid'):
        BEVGrid.from_config(dict(model=dict()))
    path = tmp_path / 'some_config.py'
    path.write_text('model = dict()\n')
    with pytest.raises(KeyError, match=f'config {path} has no top-level'):
        BEVGrid.from_config(Config.fromfile(str(path)))


def test_build_refuses_other_dicts():
    with pytest.raises(ValueError, match='point_cloud_range=..., bev_hw'):
        BEVGrid.build(dict(pc_range=VAD[0], bev_h=100, bev_w=100))


def test_downstream_ranges_are_the_models_ranges():
    # hustvl/VAD's and Bench2DriveZoo's UniAD point_cloud_range, stated
    # here from their configs (x, y, z min, then max; LiDAR frame, m).
    from projects.paver.structures.bev_grid import (
        UNIAD_B2D_POINT_CLOUD_RANGE, VAD_POINT_CLOUD_RANGE)
    assert VAD_POINT_CLOUD_RANGE == (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)
    assert UNIAD_B2D_POINT_CLOUD_RANGE == (-51.2, -51.2, -5.0, 51.2, 51.2, 3.0)


def test_cell_indices_range_borders_on_every_side():
    grid = BEVGrid(*VAD)  # cells 0.3 x 0.6 m
    x = np.array([-15.0, 14.99, -15.01, 15.0, 0.0, 0.0, 0.0, 0.0])
    y = np.array([0.0, 0.0, 0.0, 0.0, -30.0, 29.99, -30.01, 30.0])
    rows, cols, inside = grid.cell_indices(x, y)
    assert inside.tolist() == [True, True, False, False] * 2
    assert cols.tolist() == [0, 99, 0, 0, 50, 50, 0, 0]
    assert rows.tolist() == [50, 50, 0, 0, 0, 99, 0, 0]


def test_forward_mask_is_ego_x_positive_at_the_cell_centres():
    grid = BEVGrid([-3.0, -3.0, -2.0, 3.0, 3.0, 2.0], (6, 6))
    yaw = np.deg2rad(30.0)
    lidar2ego = np.eye(4)
    lidar2ego[:2, :2] = [[np.cos(yaw), -np.sin(yaw)],
                         [np.sin(yaw), np.cos(yaw)]]
    lidar2ego[:3, 3] = [0.5, -0.2, 1.8]
    centres = -2.5 + np.arange(6.0)  # 1 m cells
    ys, xs = np.meshgrid(centres, centres, indexing='ij')
    ego_x = np.cos(yaw) * xs - np.sin(yaw) * ys + 0.5
    np.testing.assert_array_equal(grid.forward_mask(lidar2ego), ego_x > 0)
    assert 0 < (ego_x > 0).sum() < 36
    # A centre exactly at ego x = 0 is not ahead.
    row = BEVGrid([-1.5, -0.5, -1.0, 1.5, 0.5, 1.0], (1, 3))
    assert row.forward_mask(np.eye(4)).tolist() == [[False, False, True]]
