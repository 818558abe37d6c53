"""Occ3D-nuScenes columns on BEV grids other than Occ3D's: nearest column
of each cell centre through lidar2ego, cropping, cells outside its range."""
import numpy as np
import pytest

from projects.paver.ops.occ3d_grid import gather_columns, occ3d_columns
from projects.paver.structures import NOMINAL_LIDAR2EGO, BEVGrid
from projects.paver.structures.occupancy import (OCC3D_IGNORE, OCC3D_RANGE,
                                                 OCC3D_SHAPE, OCC3D_VOXEL)

# 3 columns of 0.4 m (centres x = -0.3, 0.1, 0.5) by 2 rows of 0.3 m
# (centres y = -0.15, 0.15): no centre on a voxel boundary.
SMALL = BEVGrid((-0.5, -0.3, -2., 0.7, 0.3, 2.), (2, 3))
VAD_TINY = BEVGrid((-15., -30., -2., 15., 30., 2.), (100, 100))


def test_identity_lidar2ego_indexes_x_then_y():
    i, j, inside = occ3d_columns(SMALL, np.eye(4))
    # i = floor((x + 40) / 0.4): 99.25, 100.25, 101.25 along the columns.
    np.testing.assert_array_equal(i, [[99, 100, 101], [99, 100, 101]])
    # j = floor((y + 40) / 0.4): 99.625, 100.375 along the rows.
    np.testing.assert_array_equal(j, [[99, 99, 99], [100, 100, 100]])
    assert inside.all()


def test_nominal_lidar2ego_rotates_into_the_ego_frame():
    """Ego x = LiDAR y + 0.94 (forward), ego y = -LiDAR x (left)."""
    i, j, inside = occ3d_columns(SMALL, NOMINAL_LIDAR2EGO)
    # ego x = -0.15 + 0.94 -> 101.975, 0.15 + 0.94 -> 102.725 (rows).
    np.testing.assert_array_equal(i, [[101] * 3, [102] * 3])
    # ego y = 0.3, -0.1, -0.5 -> 100.75, 99.75, 98.75 (columns).
    np.testing.assert_array_equal(j, [[100, 99, 98]] * 2)
    assert inside.all()


def test_one_labelled_column_lands_on_the_vad_cell_holding_it():
    """Occ3D column (125, 105) is ego x in [10, 10.4), y in [2, 2.4): LiDAR
    y in [9.06, 9.46), x in (-2.4, -2.0]; of VAD-Tiny's 0.3 x 0.6 m cells
    only (row 65, col 42), centre (-2.25, 9.3), lies inside."""
    semantics = np.full(OCC3D_SHAPE, 17, np.uint8)
    semantics[125, 105] = np.arange(16)
    i, j, inside = occ3d_columns(VAD_TINY, NOMINAL_LIDAR2EGO)
    out = gather_columns(semantics, i, j, inside, OCC3D_IGNORE)
    assert out.shape == (100, 100, 16) and out.dtype == np.uint8
    rows, cols = np.nonzero((out != 17).any(-1))
    assert list(zip(rows, cols)) == [(65, 42)]
    np.testing.assert_array_equal(out[65, 42], np.arange(16))
    # VAD-Tiny's 30 m x 60 m lies inside Occ3D's 80 m x 80 m: all read.
    assert inside.all()
    # Cell centres reach ego x -28.76 .. 30.64 m: Occ3D x indices 28..176
    # are read, the rest cropped.
    assert (i.min(), i.max()) == (28, 176)


def test_cells_outside_occ3d_get_ignore_and_no_mask():
    """A 100 m grid of 10 m cells: centres at +-45 m are outside Occ3D's
    +-40 m, so 8 x 8 of the 10 x 10 cells are inside."""
    grid = BEVGrid((-50., -50., -2., 50., 50., 2.), (10, 10))
    i, j, inside = occ3d_columns(grid, np.eye(4))
    assert inside.sum() == 64
    assert not inside[0].any() and not inside[:, -1].any()
    mask = gather_columns(np.ones(OCC3D_SHAPE, bool), i, j, inside, False)
    labels = gather_columns(
        np.zeros(OCC3D_SHAPE, np.uint8), i, j, inside, OCC3D_IGNORE)
    assert mask.sum() == 64 * 16
    assert (labels[~inside] == OCC3D_IGNORE).all()
    assert (labels[inside] == 0).all()


def test_bad_lidar2ego_is_refused():
    with pytest.raises(ValueError, match=r'lidar2ego .*\(3, 3\)'):
        occ3d_columns(SMALL, np.eye(3))
    with pytest.raises(ValueError, match='finite'):
        occ3d_columns(SMALL, np.full((4, 4), np.nan))


def test_occ3d_range_is_its_shape_times_the_voxel():
    """(-40, -40, -1) to (40, 40, 5.4): 200 x 200 x 16 voxels of 0.4 m."""
    assert OCC3D_RANGE[:3] == (-40.0, -40.0, -1.0)
    for axis in range(3):
        assert OCC3D_RANGE[axis +
                           3] == pytest.approx(OCC3D_RANGE[axis] +
                                               OCC3D_SHAPE[axis] * OCC3D_VOXEL)


def test_translation_moves_the_columns():
    """A mount 0.94 m ahead and 0.6 m left (and 1.84 m up, which a column
    ignores): i and j shift by those distances over 0.4 m."""
    lidar2ego = np.eye(4)
    lidar2ego[:3, 3] = (0.94, 0.6, 1.84)
    i, j, inside = occ3d_columns(SMALL, lidar2ego)
    # x: -0.3, 0.1, 0.5 + 0.94 -> 101.6, 102.6, 103.6 (+40, / 0.4).
    np.testing.assert_array_equal(i, [[101, 102, 103]] * 2)
    # y: -0.15, 0.15 + 0.6 -> 101.125, 101.875.
    np.testing.assert_array_equal(j, [[101] * 3, [101] * 3])
    lidar2ego[1, 3] = -0.6
    _, j, _ = occ3d_columns(SMALL, lidar2ego)
    # y: -0.15, 0.15 - 0.6 -> 98.125, 98.875.
    np.testing.assert_array_equal(j, [[98] * 3, [98] * 3])


def test_first_and_last_columns_are_inside_their_neighbours_not():
    """0.4 m cells from -40.4 to 40.4 m: the centres -40.2 and 40.2 fall in
    columns -1 and 200 (outside, index 0), -39.8 and 39.8 in 0 and 199."""
    grid = BEVGrid((-40.4, -40.4, -2., 40.4, 40.4, 2.), (202, 202))
    i, j, inside = occ3d_columns(grid, np.eye(4))
    assert inside.sum() == 200 * 200
    assert not inside[[0, -1]].any() and not inside[:, [0, -1]].any()
    assert inside[1:-1, 1:-1].all()
    np.testing.assert_array_equal(i[1, [1, 200]], [0, 199])
    np.testing.assert_array_equal(j[[1, 200], 1], [0, 199])
    assert (i[~inside] == 0).all() and (j[~inside] == 0).all()
