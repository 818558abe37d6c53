"""What both PAVER datasets share: the steps that leave ``bev_grid`` /
``scale`` None get the dataset's grid and image scale; others keep theirs."""
import copy

import pytest

from mmdet3d.registry import DATASETS
from projects.paver.structures import BEVGrid

GRID = dict(point_cloud_range=[-10., -20., -2., 10., 20., 2.], bev_hw=(50, 50))
OWN = dict(point_cloud_range=[-15., -30., -2., 15., 30., 2.], bev_hw=(10, 10))


@pytest.mark.parametrize('dataset',
                         ('PaverNuScenesDataset', 'PaverB2DDataset'))
def test_steps_get_the_datasets_grid_and_scale(dataset):
    pipeline = [
        dict(type='PaverMultiViewScalePad', scale=None),
        dict(type='LidarEvidenceTransform', bev_grid=None),
        dict(type='PaverActionTargets', bev_grid=OWN),
        dict(type='PaverMultiViewScalePad'),  # the transform's default
    ]
    given = copy.deepcopy(pipeline)
    ds = DATASETS.build(
        dict(
            type=dataset,
            ann_file='none.pkl',
            bev_grid=GRID,
            img_scale=0.5,
            pipeline=pipeline,
            lazy_init=True))
    scale, evidence, targets, default = ds.pipeline.transforms
    assert ds.bev_grid == BEVGrid.build(GRID) and ds.img_scale == 0.5
    assert scale.scale == 0.5 and default.scale == 0.4
    assert evidence.bev_grid == BEVGrid.build(GRID)
    assert targets.bev_grid == BEVGrid.build(OWN)
    assert pipeline == given  # the config's steps are not changed in place


@pytest.mark.parametrize('key, step', [
    ('bev_grid', dict(type='PaverActionTargets', bev_grid=None)),
    ('scale', dict(type='PaverMultiViewScalePad', scale=None)),
])
def test_a_step_left_without_its_value_is_named(key, step):
    with pytest.raises(ValueError, match=f"{step['type']} leaves {key} None"):
        DATASETS.build(
            dict(
                type='PaverB2DDataset',
                ann_file='none.pkl',
                pipeline=[step],
                lazy_init=True))
