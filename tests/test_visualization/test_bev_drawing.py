"""BEV drawing primitives follow the grid they are given."""
import numpy as np
import pytest

from projects.paver.structures import NOMINAL_LIDAR2EGO, BEVGrid
from projects.paver.visualization import (draw_ego, draw_evidence,
                                          draw_rollouts, figure_to_rgb)


def test_draw_on_a_non_default_grid():
    from matplotlib.figure import Figure

    # 50 x 50 cells over x in [-10, 10), y in [-20, 20): 0.4 x 0.8 m cells.
    grid = BEVGrid((-10.0, -20.0, -2.0, 10.0, 20.0, 2.0), (50, 50))
    evidence = np.zeros(grid.bev_hw, np.uint8)
    evidence[25:] = 2  # ahead of the LiDAR occupied
    corridor = np.zeros(grid.bev_hw, bool)
    corridor[30:40, 20:30] = True
    fig = Figure(figsize=(2, 4), dpi=50)
    ax = fig.subplots()
    draw_evidence(ax, evidence, corridor, grid)
    assert ax.get_xlim() == (-10.0, 10.0) and ax.get_ylim() == (-20.0, 20.0)
    image, tint = ax.get_images()
    assert tuple(image.get_extent()) == grid.extent
    assert tuple(tint.get_extent()) == grid.extent
    origin = draw_ego(ax, None)  # the nominal mount: 0.94 m lever arm
    np.testing.assert_allclose(
        origin, np.linalg.inv(NOMINAL_LIDAR2EGO)[:2, 3], atol=1e-12)
    np.testing.assert_allclose(origin, (0.0, -0.94), atol=1e-12)
    draw_rollouts(ax, np.zeros((2, 3, 2)), NOMINAL_LIDAR2EGO)
    assert len(ax.get_lines()) == 3  # ego outline and two rollouts
    rgb = figure_to_rgb(fig)
    assert rgb.shape == (200, 100, 3) and rgb.dtype == np.uint8
    with pytest.raises(ValueError, match=r'corridor.*\(49, 50\)'):
        draw_evidence(ax, evidence, corridor[1:], grid)
