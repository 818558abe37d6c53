"""Evidence-map kernel: exact traversal against the exact rational reference,
hand-built rays, the local-ground obstacle test and bad input (ties:
``test_evidence_map_ties``)."""
import math

import numpy as np
import pytest

from projects.paver.ops.evidence_map import (FREE, OCCUPIED, RETURN_GROUND,
                                             RETURN_OBSTACLE, RETURN_SKIP,
                                             UNKNOWN, build_evidence_map,
                                             classify_returns, trace_evidence)
from projects.paver.ops.ground_estimate import (ground_grid_shape,
                                                lowest_return_ground,
                                                slope_limited_envelope)
from projects.paver.ops.return_rules import ReturnRules
from projects.paver.structures import BEVGrid
from tests.test_ops.exact_traversal import (crossed_cells_exact,
                                            exact_evidence_map)

PCR = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)
NO_BOX = (1e9, 1e9, 1e9, 1e9)  # self_box that holds nothing


def _grid(hw, pcr=PCR):
    return BEVGrid(pcr, hw)


# The slow reference is the exact rational one of ``exact_traversal``
# (Fractions and the crossing definition, not the kernel's arithmetic).
def reference_crossed_cells(u0, v0, u1, v1, h, w):
    """In-grid (row, col) cells crossed by the open segment, as a set."""
    return crossed_cells_exact(u0, v0, u1, v1, h, w)


def reference_trace(u, v, codes, origin_uv, hw):
    return exact_evidence_map(u, v, codes, origin_uv, hw)


def _trace(endpoints, codes, origin, hw):
    e = np.asarray(endpoints, dtype=np.float64).reshape(-1, 2)
    return trace_evidence(e[:, 0], e[:, 1], np.asarray(codes, np.int8), origin,
                          hw)


def _cells(grid, value):
    return set(map(tuple, np.argwhere(grid == value).tolist()))


# ---------------------------------------------------------------- reference
@pytest.mark.parametrize('hw', [(100, 100), (200, 200)])
def test_kernel_matches_reference_on_real_sweep(nuscenes_demo_sweep, hw):
    u, v, codes, _ = classify_returns(nuscenes_demo_sweep, _grid(hw))
    assert (codes != RETURN_SKIP).sum() > 15000
    origin = tuple(float(a) for a in _grid(hw).to_cell_units(0.0, 0.0))
    assert origin == (hw[1] / 2, hw[0] / 2)  # the sensor sits on a corner
    kernel = trace_evidence(u, v, codes, origin, hw)
    np.testing.assert_array_equal(kernel,
                                  reference_trace(u, v, codes, origin, hw))
    # and the full wrapper is the same map
    np.testing.assert_array_equal(
        build_evidence_map(nuscenes_demo_sweep, _grid(hw)), kernel)
    # a config dict is the same grid
    np.testing.assert_array_equal(
        build_evidence_map(nuscenes_demo_sweep,
                           dict(point_cloud_range=list(PCR), bev_hw=hw)),
        kernel)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_kernel_matches_reference_on_random_sweeps(seed):
    rng = np.random.default_rng(seed)
    hw = (int(rng.integers(3, 40)), int(rng.integers(3, 40)))
    n = 400
    # endpoints inside, outside and exactly on grid lines / corners
    e = rng.uniform(-10, 50, (n, 2))
    e[:n // 4] = np.round(e[:n // 4])
    e[n // 4:n // 2, 0] = np.round(e[n // 4:n // 2, 0] * 2) / 2
    codes = rng.integers(0, 3, n).astype(np.int8)
    # centre, near a corner, on a lattice point, random, and outside the
    # grid (lattice-aligned and not): rays then enter it late or never
    for origin in [(hw[1] / 2, hw[0] / 2), (0.3, 1.7), (2.0, 1.0),
                   tuple(rng.uniform(-5, 45, 2)), (-3.5, 7.25),
                   (hw[1] + 2.0, -2.0), (-1.3, hw[0] + 0.7)]:
        kernel = _trace(e, codes, origin, hw)
        ref = reference_trace(e[:, 0], e[:, 1], codes, origin, hw)
        np.testing.assert_array_equal(kernel, ref)
    # diagonal rays through many corners from a corner origin
    d = np.stack([np.arange(-8, 9), np.arange(-8, 9)[::-1]], 1) * 1.0 + 10
    for origin in [(10.0, 10.0), (10.5, 10.5)]:
        kernel = _trace(d, np.full(len(d), RETURN_GROUND), origin, (20, 20))
        ref = reference_trace(d[:, 0], d[:, 1], np.full(len(d), 1), origin,
                              (20, 20))
        np.testing.assert_array_equal(kernel, ref)


def test_default_sensor_origin_is_the_lidar_origin():
    # Rays start at the LiDAR frame's origin unless told otherwise: a patch
    # of flat ground with a wall on it, seen from there, and the same seen
    # from 1 m further back, give different ray cones.
    xs, ys = np.meshgrid(np.linspace(-4, 4, 17), np.linspace(6, 10, 9))
    ground = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -1.8)], 1)
    wall = np.stack(
        [np.linspace(-3, 3, 25),
         np.full(25, 8.0),
         np.full(25, -0.8)], 1)
    pts = np.concatenate([ground, wall])
    grid = dict(point_cloud_range=list(PCR), bev_hw=(60, 30))
    default = build_evidence_map(pts, grid)
    np.testing.assert_array_equal(
        default, build_evidence_map(pts, grid, sensor_origin=(0.0, 0.0)))
    assert (default == OCCUPIED).sum() >= 6 and (default == FREE).sum() > 20
    assert not np.array_equal(
        default, build_evidence_map(pts, grid, sensor_origin=(0.0, -1.0)))


# -------------------------------------------------------------- hand-built
def test_ray_along_a_row():
    grid = _trace([(6.5, 1.5)], [RETURN_OBSTACLE], (0.5, 1.5), (4, 8))
    assert _cells(grid, FREE) == {(1, c) for c in range(6)}
    assert _cells(grid, OCCUPIED) == {(1, 6)}


def test_ray_along_a_diagonal_skips_side_cells():
    grid = _trace([(3.5, 3.5)], [RETURN_GROUND], (0.5, 0.5), (5, 5))
    assert _cells(grid, FREE) == {(0, 0), (1, 1), (2, 2), (3, 3)}
    assert _cells(grid, OCCUPIED) == set()


def test_ray_through_a_cell_corner():
    # O = (0.75, 0.5), P = (1.75, 2.5) meets u = 1 and v = 1 at t = 0.25.
    grid = _trace([(1.75, 2.5)], [RETURN_OBSTACLE], (0.75, 0.5), (4, 4))
    assert _cells(grid, FREE) == {(0, 0), (1, 1)}
    assert _cells(grid, OCCUPIED) == {(2, 1)}
    assert grid[0, 1] == UNKNOWN and grid[1, 0] == UNKNOWN


def test_ray_ending_exactly_on_a_cell_border():
    # Forward: P on line u = 3 -> crossed cols 0..2, endpoint cell col 3.
    grid = _trace([(3.0, 0.5)], [RETURN_OBSTACLE], (0.5, 0.5), (1, 5))
    assert _cells(grid, FREE) == {(0, 0), (0, 1), (0, 2)}
    assert _cells(grid, OCCUPIED) == {(0, 3)}
    grid = _trace([(3.0, 0.5)], [RETURN_GROUND], (0.5, 0.5), (1, 5))
    assert _cells(grid, FREE) == {(0, 0), (0, 1), (0, 2), (0, 3)}
    # Backward: P on line u = 1 -> crossed cols 3..1, endpoint cell col 1.
    grid = _trace([(1.0, 0.5)], [RETURN_OBSTACLE], (3.5, 0.5), (1, 5))
    assert _cells(grid, FREE) == {(0, 2), (0, 3)}
    assert _cells(grid, OCCUPIED) == {(0, 1)}


def test_ray_along_a_grid_line_uses_half_open_cells():
    # The line u = 2 belongs to column 2 ([2, 3)).
    grid = _trace([(2.0, 3.5)], [RETURN_GROUND], (2.0, 0.5), (4, 4))
    assert _cells(grid, FREE) == {(0, 2), (1, 2), (2, 2), (3, 2)}


def test_off_centre_sensor_and_non_square_cells():
    # 4 x 6 grid over x [-3, 3), y [-6, 6): dx = 1 m, dy = 3 m.
    pcr = (-3.0, -6.0, -2.0, 3.0, 6.0, 2.0)
    ground = [(x, y, -1.8) for x in np.arange(-2.75, 3, 0.5)
              for y in np.arange(-5.75, 6, 0.5)]
    # obstacle at (2.5, 4.5): cell (3, 5); sensor off-centre at (-1.5, -4.5)
    # (cell units (1.5, 0.5)); the ray is the diagonal u: 1.5 -> 5.5,
    # v: 0.5 -> 3.5 in cell units: slope 3/4.
    pts = np.array([(2.5, 4.5, -1.8), (2.5, 4.5, -0.5)], np.float64)
    kw = dict(rules=ReturnRules(min_range=0.0, self_box=NO_BOX))
    grid = build_evidence_map(
        pts, _grid((4, 6), pcr), sensor_origin=(-1.5, -4.5), **kw)
    u0, v0, u1, v1 = 1.5, 0.5, 5.5, 3.5
    expected = reference_crossed_cells(u0, v0, u1, v1, 4, 6)
    assert expected == {(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4),
                        (3, 5)}
    assert _cells(grid, OCCUPIED) == {(3, 5)}
    assert _cells(grid, FREE) == expected - {(3, 5)}
    # a dense ground carpet frees more but never occupies
    grid = build_evidence_map(
        np.array(ground), _grid((4, 6), pcr), sensor_origin=(-1.5, -4.5), **kw)
    assert _cells(grid, OCCUPIED) == set()
    assert (grid == FREE).all()


def test_hidden_obstacle_stays_unknown():
    # Obstacle A at col 3 of row 1; the LiDAR sees nothing behind it, so
    # the hidden obstacle B's cell (col 6) and the cells between stay UNKNOWN.
    grid = _trace([(3.5, 1.5)], [RETURN_OBSTACLE], (0.5, 1.5), (3, 8))
    assert grid[1, 3] == OCCUPIED
    assert (grid[1, 4:] == UNKNOWN).all()
    assert (grid[1, :3] == FREE).all()


def test_rays_leaving_the_grid_free_inside_and_mark_nothing_outside():
    grid = _trace([(20.5, 1.5), (-30.0, 2.5)], [RETURN_OBSTACLE] * 2,
                  (2.5, 1.5), (3, 6))
    assert _cells(grid, OCCUPIED) == set()
    # the left ray meets v = 2 only at t = 0.5, far outside the grid
    assert _cells(grid, FREE) == {(1, c) for c in range(6)}
    np.testing.assert_array_equal(
        grid,
        reference_trace(
            np.array([20.5, -30.0]), np.array([1.5, 2.5]), np.array([2, 2]),
            (2.5, 1.5), (3, 6)))


def test_obstacle_overrides_free_and_zero_length_ray():
    # ray 1 crosses (1, 2), ray 2 ends there as an obstacle
    grid = _trace([(5.5, 1.5), (2.5, 1.5)], [RETURN_GROUND, RETURN_OBSTACLE],
                  (0.5, 1.5), (3, 6))
    assert grid[1, 2] == OCCUPIED and grid[1, 5] == FREE
    # endpoint at the origin: nothing crossed, the endpoint cell occupied
    grid = _trace([(0.5, 1.5)], [RETURN_OBSTACLE], (0.5, 1.5), (3, 6))
    assert _cells(grid, OCCUPIED) == {(1, 0)} and _cells(grid, FREE) == set()


# ----------------------------------------------------------- local ground
def test_slope_limited_envelope_hand_computed():
    low = np.full((1, 5), np.inf)
    low[0, 0] = 0.0
    low[0, 4] = 1.0
    g = slope_limited_envelope(low, 1.0, 0.1)
    np.testing.assert_allclose(g[0], [0.0, 0.1, 0.2, 0.3, 0.4])
    # Only the backward pass carries a value from the last column left.
    low = np.array([[np.inf, np.inf, 0.0]])
    np.testing.assert_allclose(
        slope_limited_envelope(low, 1.0, 0.1)[0], [0.2, 0.1, 0.0])
    low = np.full((3, 3), np.inf)
    low[1, 1] = -1.0
    g = slope_limited_envelope(low, 2.0, 0.5)
    np.testing.assert_allclose(
        g, [[-1 + math.sqrt(2), 0, -1 + math.sqrt(2)], [0, -1, 0],
            [-1 + math.sqrt(2), 0, -1 + math.sqrt(2)]])
    g = lowest_return_ground(
        np.array([0.5, 0.7, 9.0]), np.array([0.5, 0.2, 9.0]),
        np.array([3.0, 2.0, -9.0]), np.array([True, True, False]), 0.0, 0.0,
        1.0, 1, 2, 0.0)
    np.testing.assert_allclose(g, [[2.0, 2.0]])
    # A return on the grid's lower x and y edges is in its first cell.
    g = lowest_return_ground(
        np.array([0.0]), np.array([0.0]), np.array([1.5]), np.array([True]),
        0.0, 0.0, 1.0, 1, 2, 0.0)
    np.testing.assert_allclose(g, [[1.5, 1.5]])


def test_lowest_return_ground_cells_edges_and_diagonals():
    """Cells of side 0.5 m (rows by y); returns on the far edges or just
    below the lower one are outside; an unusable return skips only
    itself; the backward pass reaches a cell diagonally from lower left."""

    def ground(xs, ys, zs, usable=None, rows=2, cols=1):
        usable = np.ones(len(xs), bool) if usable is None else usable
        return lowest_return_ground(
            np.array(xs, float), np.array(ys, float), np.array(zs, float),
            np.array(usable), 0.0, 0.0, 0.5, rows, cols, 10.0)

    # y 0.6 m is row 1; one row away the ground may rise 10 x 0.5 m.
    np.testing.assert_allclose(ground([0.2], [0.6], [1.0]), [[6.0], [1.0]])
    for x, y in ((0.5, 0.2), (0.2, 1.0), (0.2, -0.1)):
        assert np.isinf(ground([x], [y], [1.0])).all(), (x, y)
    np.testing.assert_allclose(
        ground([9.0, 0.2], [9.0, 0.6], [-5.0, 1.0], [False, True]),
        [[6.0], [1.0]])
    low = np.full((2, 2), np.inf)
    low[1, 0] = 0.0
    g = slope_limited_envelope(low, 1.0, 1.0)
    np.testing.assert_allclose(g, [[1.0, math.sqrt(2)], [0.0, 1.0]])


def test_a_return_at_max_height_casts_and_far_returns_read_the_border():
    """A return exactly ``max_height`` above its ground is kept (an
    obstacle); one far below the ground grid reads the grid's first row."""
    from projects.paver.ops import evidence_map as em
    grid = _grid((60, 30))
    rules = ReturnRules()
    xs, ys = np.meshgrid(np.arange(4.5, 8.0), np.arange(4.5, 8.0))
    flat = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -2.0)], 1)
    top = [[6.5, 6.5, -2.0 + rules.max_height]]  # 2.0 m above, exactly
    _, _, codes, _ = classify_returns(np.concatenate([flat, top]), grid)
    assert codes[-1] == RETURN_OBSTACLE
    far = np.array([[5.2, -30.0 - rules.ground_margin - 7.0, -2.0]])
    _, gk, _ = em._usable_returns(
        *em._kernel_inputs(far, grid, (0.0, 0.0), rules))
    fc = (5.2 + 15.0 + rules.ground_margin) / rules.ground_cell
    assert gk.tolist() == [int(fc)]  # row 0, its own column


def test_sloped_ground_is_not_an_obstacle_but_a_box_is():
    # Road rising 4 % forward plus a 1 m tall box at y = 10.
    rng = np.random.default_rng(0)
    xy = rng.uniform((-14, -29), (14, 29), (6000, 2))
    z = -1.84 + 0.04 * xy[:, 1]
    box = np.stack(
        np.meshgrid(np.linspace(-1, 1, 9), [10.0], np.linspace(0.1, 1.0, 6)),
        -1).reshape(-1, 3)
    box[:, 2] += -1.84 + 0.4
    pts = np.concatenate([np.c_[xy, z], box])
    grid = build_evidence_map(pts, _grid((100, 100)))
    rows, cols = np.nonzero(grid == OCCUPIED)
    y = -30 + (rows + 0.5) * 0.6
    x = -15 + (cols + 0.5) * 0.3
    assert len(rows) > 0
    assert np.all(np.abs(y - 10.0) < 0.6) and np.all(np.abs(x) < 1.2)
    # a fixed threshold (ground at -1.84 m everywhere) would paint the road
    _, _, codes, _ = classify_returns(
        pts,
        _grid((100, 100)),
        rules=dict(ground_max_slope=0.0, ground_cell=100))
    assert (codes[:6000] == RETURN_OBSTACLE).sum() > 1000


def test_returns_whose_ground_was_never_seen_cast_no_ray():
    # Every return beyond the ground grid (BEV range + 10 m margin: |x| <
    # 25 m, |y| < 40 m): none shapes the ground, so the local ground is
    # unknown everywhere. Such a return is no evidence: it casts no ray.
    # (At HEAD the unknown ground was +inf, every return "ground", and its
    # ray freed every cell on the way: an all-FREE map from no evidence.)
    grid = _grid((100, 100))
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 500)
    far = np.c_[60 * np.cos(ang), 60 * np.sin(ang),
                rng.uniform(-2.0, 0.0, 500)]
    _, _, codes, ground = classify_returns(far, grid)
    assert np.isinf(ground).all()
    assert (codes == RETURN_SKIP).all()
    assert (build_evidence_map(far, grid) == UNKNOWN).all()
    # A mix: with one usable return on the ground grid the slope-limited
    # envelope is finite everywhere (known ground is all or nothing), so
    # the same far returns read their nearest border cell and cast by
    # their height above it.
    pts = np.concatenate([far, [[5.0, 5.0, -1.8]]])
    _, _, codes, ground = classify_returns(pts, grid)
    assert np.isfinite(ground).all()
    rules = ReturnRules()
    rows, cols = ground_grid_shape(grid, rules.ground_cell,
                                   rules.ground_margin)
    c = np.clip(
        (far[:, 0] - (grid.x_min - rules.ground_margin)) / rules.ground_cell,
        0, cols - 1).astype(int)
    r = np.clip(
        (far[:, 1] - (grid.y_min - rules.ground_margin)) / rules.ground_cell,
        0, rows - 1).astype(int)
    height = far[:, 2] - ground[r, c]
    expected = np.where(
        height > rules.max_height, RETURN_SKIP,
        np.where(height > rules.obstacle_height, RETURN_OBSTACLE,
                 RETURN_GROUND))
    np.testing.assert_array_equal(codes[:500], expected)
    assert (codes[:500] != RETURN_SKIP).sum() > 100
    assert codes[500] == RETURN_GROUND
    assert (build_evidence_map(pts, grid) == FREE).sum() > 100


def test_valid_return_rules():
    pts = np.array([
        [0.5, 0.5, -0.3],  # roof: within min_range
        [0.0, 2.4, -1.0],  # bonnet: inside self_box, beyond min_range
        [5.0, 5.0, -1.8],  # ground
        [5.2, 5.2, -1.2],  # obstacle (0.6 m above the ground next to it)
        [5.4, 5.4, 1.0],  # 2.8 m up: overhang, dropped
        [np.nan, 1.0, 0.0],
        [np.inf, 1.0, 0.0],
        # ground just outside each side of self_box (-1, -1.8, 1, 2.7),
        # beyond min_range: kept
        [-1.1, 2.5, -1.8],
        [1.1, 2.5, -1.8],
        [0.99, -1.9, -1.8],
        [0.5, 2.8, -1.8],
        # just inside each side: dropped
        [-0.9, 2.5, -1.8],
        [0.9, 2.5, -1.8],
        [0.99, -1.79, -1.8],
        [0.5, 2.6, -1.8],
    ])
    _, _, codes, _ = classify_returns(pts, _grid((100, 100)))
    assert codes.tolist() == [
        RETURN_SKIP, RETURN_SKIP, RETURN_GROUND, RETURN_OBSTACLE, RETURN_SKIP,
        RETURN_SKIP, RETURN_SKIP
    ] + [RETURN_GROUND] * 4 + [RETURN_SKIP] * 4


# --------------------------------------------------------------- bad input
@pytest.mark.parametrize('pts', [
    np.zeros((0, 5), np.float32),
    np.zeros((0, ), np.float32),
    np.array([[0.1, 0.2, -0.2, 0, 0], [0.0, 0.0, 0.0, 0, 0]], np.float32),
    np.array([[np.nan, 3.0, -1.8], [np.inf, 5.0, -1.0], [4.0, -np.inf, 0]]),
])
def test_bad_input_gives_all_unknown(pts):
    for hw in [(100, 100), (7, 13)]:
        grid = build_evidence_map(pts, _grid(hw))
        assert grid.shape == hw and grid.dtype == np.uint8
        assert (grid == UNKNOWN).all()


def test_argument_errors():
    with pytest.raises(ValueError, match='points_xyz'):
        build_evidence_map(np.zeros((4, 2)), _grid((10, 10)))
    with pytest.raises(ValueError, match='point_cloud_range'):
        build_evidence_map(
            np.zeros((1, 3)),
            dict(point_cloud_range=(0, 0, 1), bev_hw=(10, 10)))
    with pytest.raises(ValueError, match='bev_hw'):
        build_evidence_map(
            np.zeros((1, 3)), dict(point_cloud_range=PCR, bev_hw=(0, 10)))
    with pytest.raises(ValueError, match='bev_hw'):
        trace_evidence(
            np.zeros(1), np.zeros(1), np.zeros(1, np.int8), (0.0, 0.0), (10, ))
    with pytest.raises(ValueError, match='sensor_origin'):
        build_evidence_map(
            np.zeros((1, 3)), _grid((10, 10)), sensor_origin=(0.0, 0.0, 1.8))
    with pytest.raises(ValueError, match='ground_cell'):
        build_evidence_map(
            np.zeros((1, 3)), _grid((10, 10)), rules=dict(ground_cell=0.0))


def test_ground_grid_covers_the_bev_range_plus_margin():
    # 30 m + 2 x 10 m = 50 columns, 60 m + 20 m = 80 rows of 1 m cells
    assert ground_grid_shape(_grid((100, 100)), 1.0, 10.0) == (80, 50)
    # partial cells round up; a margin-free tiny grid keeps one cell
    assert ground_grid_shape(_grid((7, 3)), 0.7, 0.0) == (86, 43)
    assert ground_grid_shape(
        BEVGrid((0., 0., 0., 0.1, 0.1, 1.), (2, 2)), 5.0, 0.0) == (1, 1)
    with pytest.raises(ValueError, match='cell'):
        ground_grid_shape(_grid((10, 10)), 0.0, 1.0)
    with pytest.raises(ValueError, match='margin must be >= 0'):
        ground_grid_shape(_grid((10, 10)), 1.0, -0.5)
