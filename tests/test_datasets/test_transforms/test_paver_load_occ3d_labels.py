"""PaverLoadOcc3DLabels: the gts/<scene_name>/<token>/labels.npz layout,
the mapping onto the model's grid, and the errors that name the file."""
import os
import os.path as osp

import numpy as np
import pytest

from projects.paver.datasets.transforms import PaverLoadOcc3DLabels
from projects.paver.structures import NOMINAL_LIDAR2EGO
from projects.paver.structures.occupancy import OCC3D_IGNORE, OCC3D_SHAPE

GRID = dict(
    point_cloud_range=[-15., -30., -2., 15., 30., 2.], bev_hw=(100, 100))


def _write_labels(root, scene='scene-0061', token='tok0', shape=OCC3D_SHAPE):
    folder = osp.join(root, scene, token)
    os.makedirs(folder, exist_ok=True)
    semantics = np.full(shape, 17, np.uint8)
    mask_camera = np.zeros(shape, np.uint8)
    mask_lidar = np.ones(shape, np.uint8)
    if shape == OCC3D_SHAPE:
        # Column (125, 105) holds VAD-Tiny cell (65, 42) (tests/test_ops).
        semantics[125, 105, :4] = (1, 2, 3, 4)
        mask_camera[125, 105, :2] = 1
    path = osp.join(folder, 'labels.npz')
    np.savez_compressed(
        path,
        semantics=semantics,
        mask_lidar=mask_lidar,
        mask_camera=mask_camera)
    return path


def _results(**kwargs):
    return dict(
        dict(
            token='tok0',
            scene_name='scene-0061',
            lidar2ego=NOMINAL_LIDAR2EGO.copy()), **kwargs)


def test_loads_and_maps_onto_the_model_grid(tmp_path):
    _write_labels(str(tmp_path))
    step = PaverLoadOcc3DLabels(bev_grid=GRID, occ_root=str(tmp_path))
    out = step.transform(_results())
    sem, cam, lidar = (
        out[k] for k in ('occ_semantics', 'occ_mask_camera', 'occ_mask_lidar'))
    assert sem.shape == cam.shape == lidar.shape == (100, 100, 16)
    assert sem.dtype == np.uint8 and cam.dtype == lidar.dtype == np.bool_
    np.testing.assert_array_equal(sem[65, 42, :5], [1, 2, 3, 4, 17])
    assert (np.argwhere(cam) == [[65, 42, 0], [65, 42, 1]]).all()
    assert cam.sum() == 2 and lidar.all()  # the grid is inside Occ3D's
    assert (sem != 17).sum() == 4
    assert out['bev_grid'] == dict(
        point_cloud_range=GRID['point_cloud_range'], bev_hw=[100, 100])
    assert 'PaverLoadOcc3DLabels(bev_grid=BEVGrid(' in repr(step)


def test_a_grid_beyond_occ3d_gets_ignore_outside(tmp_path):
    _write_labels(str(tmp_path))
    grid = dict(
        point_cloud_range=[-50., -50., -2., 50., 50., 2.], bev_hw=(10, 10))
    out = PaverLoadOcc3DLabels(grid, str(tmp_path)).transform(
        _results(lidar2ego=np.eye(4)))
    outside = (out['occ_semantics'] == OCC3D_IGNORE).all(-1)
    assert outside.sum() == 100 - 64
    assert not out['occ_mask_lidar'][outside].any()
    assert out['occ_mask_lidar'][~outside].all()


def test_occ_path_of_the_info_wins(tmp_path):
    path = _write_labels(str(tmp_path), scene='elsewhere', token='x')
    step = PaverLoadOcc3DLabels(GRID, occ_root=str(tmp_path / 'nothing'))
    assert step.label_path(_results(occ_path=osp.dirname(path))) == path
    assert step.label_path(_results(occ_path=path)) == path
    out = step.transform(_results(occ_path=osp.dirname(path)))
    assert out['occ_mask_camera'].sum() == 2


def test_errors_name_the_sample_and_the_file(tmp_path):
    step = PaverLoadOcc3DLabels(GRID, occ_root=str(tmp_path))
    missing = osp.join(str(tmp_path), 'scene-0061', 'tok0', 'labels.npz')
    with pytest.raises(FileNotFoundError, match=f'tok0 not found: {missing}'):
        step.transform(_results())
    with pytest.raises(KeyError, match="sample tok0 has no 'scene_name'"):
        step.transform(_results(scene_name=''))
    with pytest.raises(KeyError, match='lidar2ego'):
        step.transform(dict(token='tok0', scene_name='scene-0061'))
    _write_labels(str(tmp_path), shape=(100, 100, 16))
    with pytest.raises(
            ValueError,
            match=r'semantics has shape \(100, 100, 16\), '
            r'expected \(200, 200, 16\)'):
        step.transform(_results())
    np.savez(missing, semantics=np.zeros(OCC3D_SHAPE, np.uint8))
    with pytest.raises(KeyError, match=r"no \['mask_lidar', 'mask_camera'\]"):
        step.transform(_results())
    # A label file is read without running code: pickled objects refused.
    np.savez(
        missing,
        semantics=np.array([dict(a=1)], dtype=object),
        mask_lidar=np.zeros(OCC3D_SHAPE, bool),
        mask_camera=np.zeros(OCC3D_SHAPE, bool))
    with pytest.raises(ValueError, match='allow_pickle=False'):
        step.transform(_results())


def test_the_occ3d_config_pipeline_on_the_demo(demo_scene, tmp_path):
    """The Occ3D config's training pipeline on a demo keyframe with labels
    written in Occ3D's layout: the sample's scene name and token find the
    file, the packed gt_paver holds the labels on the model's grid."""
    import json

    from mmengine.config import Config

    from mmdet3d.registry import DATASETS
    from tests.conftest import PROJECT_ROOT
    cfg = Config.fromfile(
        osp.join(PROJECT_ROOT, 'configs', 'paver',
                 'occ3d_vad-tiny_4xb4-cosine-20e_nus.py'))
    with open(osp.join(demo_scene['root'], 'demo_meta.json')) as f:
        frame = json.load(f)['frames'][0]
    occ_root = str(tmp_path / 'gts')
    _write_labels(occ_root, frame['scene_name'], frame['sample_token'])
    dataset_cfg = dict(cfg.train_dataloader.dataset)
    dataset_cfg.update(
        ann_file=demo_scene['infos'], data_root=demo_scene['root'])
    dataset_cfg['pipeline'] = [
        dict(step, occ_root=occ_root)
        if step['type'] == 'PaverLoadOcc3DLabels' else step
        for step in dataset_cfg['pipeline']
    ]
    dataset = DATASETS.build(dataset_cfg)
    packed = dataset[0]
    sample = packed['data_samples']
    assert sample.metainfo['token'] == frame['sample_token']
    gt = sample.gt_paver
    assert set(
        gt.keys()) == {'occ_semantics', 'occ_mask_camera', 'occ_mask_lidar'}
    assert gt.occ_semantics.shape == (100, 100, 16)
    # The demo's LiDAR mount is nuScenes' nominal one (tests/test_ops).
    assert gt.occ_semantics[65, 42, :4].tolist() == [1, 2, 3, 4]
    assert int(gt.occ_mask_camera.sum()) == 2
    assert packed['inputs']['img'].shape[0] == 6
