"""BEVGrid.cell_indices: the cell of a point, half-open, in cell units."""
import numpy as np

from projects.paver.structures import BEVGrid


def test_cell_indices_half_open_and_nan():
    # 50 x 40 cells over x [-10, 10), y [-20, 20): 0.5 m x 0.8 m.
    grid = BEVGrid((-10., -20., -2., 10., 20., 2.), (50, 40))
    x = np.array([-10., 9.99, 10., 0.26, np.nan, -10.01, 3.0])
    y = np.array([-20., 19.99, 0., -0.01, 0., 0., 20.])
    rows, cols, inside = grid.cell_indices(x, y)
    np.testing.assert_array_equal(
        inside, [True, True, False, True, False, False, False])
    np.testing.assert_array_equal(rows[inside], [0, 49, 24])
    np.testing.assert_array_equal(cols[inside], [0, 39, 20])
    # out-of-range entries are 0, never clamped to a border cell
    assert (rows[~inside] == 0).all() and (cols[~inside] == 0).all()
    assert rows.dtype == cols.dtype == np.int64 and inside.dtype == bool


def test_cell_indices_agree_with_cell_centres_and_shapes():
    grid = BEVGrid((-15., -30., -2., 15., 30., 2.), (100, 100))
    x, y = grid.cell_centers()
    rows, cols, inside = grid.cell_indices(x, y)
    assert inside.all() and rows.shape == (100, 100)
    np.testing.assert_array_equal(rows, np.arange(100)[:, None].repeat(100, 1))
    np.testing.assert_array_equal(cols, np.arange(100)[None].repeat(100, 0))
    # any leading shape, e.g. queries (S, T, K)
    rows, _, inside = grid.cell_indices(
        np.zeros((2, 3, 5)), np.full((2, 3, 5), 0.3))
    assert rows.shape == inside.shape == (2, 3, 5) and (rows == 50).all()
