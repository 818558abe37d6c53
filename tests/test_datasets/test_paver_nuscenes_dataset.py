"""PaverNuScenesDataset on the real nuScenes frame and on hand-made infos."""
import copy
import os.path as osp
import pickle

import numpy as np
import pytest
from pyquaternion import Quaternion

from projects.paver.datasets import VAD_CAMERA_ORDER, PaverNuScenesDataset
from tests.conftest import NUSCENES_DEMO_INFO


def _project(lidar2img: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) and depth (N,) of LiDAR points through a 4x4 lidar2img."""
    hom = np.concatenate([xyz, np.ones((len(xyz), 1))], axis=1) @ lidar2img.T
    return hom[:, :2] / hom[:, 2:3], hom[:, 2]


def _box_hits(sample: dict, raw: dict, scale: float = 1.0) -> tuple:
    """Count annotated 3D box centres that project inside the matching 2D box.

    ``cam_instances`` (real nuScenes ground truth) hold camera-frame boxes;
    each is matched to the LiDAR-frame ``instances`` box whose centre, moved
    into the camera by ``lidar2cam``, is nearest. Returns (hits, total).
    """
    # nuScenes-derived mmdet3d infos store gravity centres in both frames.
    centres = np.array([ins['bbox_3d'][:3] for ins in raw['instances']])
    hits = total = 0
    for cam_idx, cam in enumerate(VAD_CAMERA_ORDER):
        lidar2cam = np.asarray(raw['images'][cam]['lidar2cam'])
        cam_centres = (
            np.c_[centres, np.ones(len(centres))] @ lidar2cam.T)[:, :3]
        uv, depth = _project(np.asarray(sample['lidar2img'][cam_idx]), centres)
        for ins in raw['cam_instances'][cam]:
            nearest = np.argmin(
                np.linalg.norm(
                    cam_centres - np.asarray(ins['bbox_3d'][:3]), axis=1))
            x0, y0, x1, y1 = np.asarray(ins['bbox']) * scale
            u, v = uv[nearest]
            total += 1
            hits += int(depth[nearest] > 0 and x0 <= u <= x1 and y0 <= v <= y1)
    return hits, total


def _vad_infos_from_real(raw: dict, data_root: str) -> list:
    """The real frame written as VAD infos (three copies, 0.5 s apart)."""
    lidar2ego = np.asarray(raw['lidar_points']['lidar2ego'])
    ego2global = np.asarray(raw['ego2global'])
    infos = []
    for i in range(3):
        moved = ego2global.copy()
        moved[:3, 3] += moved[:3, 0] * 3.0 * i  # 3 m forward per 0.5 s = 6 m/s
        cams = {}
        for cam in VAD_CAMERA_ORDER:
            cam2lidar = np.linalg.inv(
                np.asarray(raw['images'][cam]['lidar2cam']))
            cams[cam] = dict(
                data_path=osp.join(data_root, raw['images'][cam]['img_path']),
                sensor2lidar_rotation=cam2lidar[:3, :3],
                sensor2lidar_translation=cam2lidar[:3, 3],
                cam_intrinsic=np.asarray(raw['images'][cam]['cam2img']))
        infos.append(
            dict(
                token=f'tok{i}',
                prev=f'tok{i - 1}' if i else '',
                next=f'tok{i + 1}' if i < 2 else '',
                scene_token='scene',
                timestamp=int(1532402927647951 + i * 500000),
                lidar_path=osp.join(data_root,
                                    raw['lidar_points']['lidar_path']),
                lidar2ego_translation=lidar2ego[:3, 3],
                lidar2ego_rotation=Quaternion(
                    matrix=lidar2ego[:3, :3], atol=1e-5).elements,
                ego2global_translation=moved[:3, 3],
                ego2global_rotation=Quaternion(
                    matrix=moved[:3, :3], atol=1e-5).elements,
                cams=cams,
                can_bus=np.zeros(18)))
    return infos


def _write(tmp_path, obj, name='infos.pkl') -> str:
    path = str(tmp_path / name)
    with open(path, 'wb') as f:
        pickle.dump(obj, f)
    return path


@pytest.fixture(scope='module')
def real_dataset(nuscenes_demo_dir):
    return PaverNuScenesDataset(
        ann_file=osp.join(nuscenes_demo_dir, NUSCENES_DEMO_INFO),
        data_root=nuscenes_demo_dir)


def test_reads_mmdet3d_info_of_real_frame(real_dataset, nuscenes_demo_info):
    assert len(real_dataset) == 1
    assert real_dataset.metainfo['info_format'] == 'mmdet3d'
    sample = real_dataset.get_data_info(0)
    raw = nuscenes_demo_info['data_list'][0]
    assert sample['token'] == raw['token']
    assert list(sample['images']) == list(VAD_CAMERA_ORDER)
    for cam, path in zip(VAD_CAMERA_ORDER, sample['img_filename']):
        assert path.endswith(
            raw['images'][cam]['img_path']) and osp.isfile(path)
    assert osp.isfile(sample['lidar_path'])
    assert len(sample['lidar2img']) == 6
    np.testing.assert_allclose(sample['lidar2ego'],
                               raw['lidar_points']['lidar2ego'])
    np.testing.assert_allclose(sample['ego2global'], raw['ego2global'])
    # No CAN bus and no neighbours in this file: the configured default.
    assert sample['speed_source'] == 'default'
    assert sample['ego_speed'] == 5.0
    can_bus = sample['can_bus']
    assert can_bus.shape == (18, )
    np.testing.assert_array_equal(can_bus[[0, 1, 2, 17]], 0.0)
    rot = Quaternion(can_bus[3:7]).rotation_matrix
    np.testing.assert_allclose(
        rot, np.asarray(raw['ego2global'])[:3, :3], atol=1e-5)
    yaw = np.arctan2(rot[1, 0], rot[0, 0]) % (2 * np.pi)
    assert can_bus[16] == pytest.approx(yaw, abs=1e-6)


def test_box_centres_project_into_2d_boxes(real_dataset, nuscenes_demo_info):
    raw = nuscenes_demo_info['data_list'][0]
    hits, total = _box_hits(real_dataset.get_data_info(0), raw)
    assert total > 30
    assert hits / total >= 0.9, (
        f'{hits}/{total} box centres inside their 2D box')


def test_projection_holds_after_vad_tiny_rescale(nuscenes_demo_dir,
                                                 nuscenes_demo_info):
    dataset = PaverNuScenesDataset(
        ann_file=osp.join(nuscenes_demo_dir, NUSCENES_DEMO_INFO),
        data_root=nuscenes_demo_dir,
        pipeline=[
            dict(type='LoadMultiViewImageFromFiles', num_views=6),
            dict(type='PaverMultiViewScalePad', scale=0.4, size_divisor=32),
        ])
    results = dataset[0]
    assert [img.shape for img in results['img']] == [(384, 640, 3)] * 6
    assert results['img_shape'] == [(384, 640)] * 6
    assert results['resize_img_shape'] == [(360, 640)] * 6
    # The padding is black and at the bottom only.
    assert all(img[360:].max() == 0 for img in results['img'])
    raw = nuscenes_demo_info['data_list'][0]
    hits, total = _box_hits(results, raw, scale=0.4)
    assert hits / total >= 0.9, f'{hits}/{total} after the 0.4 rescale'
    # Only the pixel rows of the projection scale.
    original = dataset.get_data_info(0)['lidar2img'][0]
    np.testing.assert_allclose(results['lidar2img'][0][:2], original[:2] * 0.4)
    np.testing.assert_allclose(results['lidar2img'][0][2:], original[2:])


def test_loads_real_sweep(nuscenes_demo_dir):
    dataset = PaverNuScenesDataset(
        ann_file=osp.join(nuscenes_demo_dir, NUSCENES_DEMO_INFO),
        data_root=nuscenes_demo_dir,
        pipeline=[
            dict(
                type='LoadPointsFromFile',
                coord_type='LIDAR',
                load_dim=5,
                use_dim=5)
        ])
    points = dataset[0]['points']
    assert points.tensor.shape == (34688, 5)
    assert np.isfinite(points.tensor.numpy()).all()


def test_vad_format_matches_mmdet3d_format(tmp_path, real_dataset,
                                           nuscenes_demo_dir,
                                           nuscenes_demo_info):
    infos = _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                                 nuscenes_demo_dir)
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path,
                        dict(infos=infos, metadata=dict(version='test'))))
    assert dataset.metainfo['info_format'] == 'vad'
    vad, ref = dataset.get_data_info(0), real_dataset.get_data_info(0)
    for key in ('lidar2img', 'lidar2cam', 'cam2img'):
        np.testing.assert_allclose(
            np.stack(vad[key]), np.stack(ref[key]), atol=1e-5)
    np.testing.assert_allclose(vad['lidar2ego'], ref['lidar2ego'], atol=1e-6)
    np.testing.assert_allclose(vad['can_bus'], ref['can_bus'], atol=1e-6)
    assert vad['img_filename'] == ref['img_filename']


def test_speed_sources(tmp_path, nuscenes_demo_dir, nuscenes_demo_info):
    infos = _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                                 nuscenes_demo_dir)
    # Sample 1 has a CAN record: VAD's gt_ego_lcf_feat[7] is the speed.
    infos[1]['can_bus'] = np.r_[np.zeros(7), [0.1, 0.0, 9.8],
                                np.zeros(3), [7.2, 0.1, 0.0], [0.0, 0.0]]
    infos[1]['gt_ego_lcf_feat'] = np.array(
        [7.2, 0.1, 0, 0, 0, 4.084, 1.85, 7.25, 0])
    # Sample 2's only neighbour is too far in time to give a speed.
    infos[2]['timestamp'] = infos[1]['timestamp'] + 2_000_000
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path, dict(infos=infos, metadata={})),
        default_speed=3.0)
    got = [(dataset.get_data_info(i)['speed_source'],
            dataset.get_data_info(i)['ego_speed']) for i in range(3)]
    # Speed over the ground: the xy part of 3 m along the (slightly pitched)
    # ego x axis per 0.5 s.
    ego_x = np.asarray(nuscenes_demo_info['data_list'][0]['ego2global'])[:2, 0]
    assert got[0][0] == 'ego_pose'
    assert got[0][1] == pytest.approx(6.0 * np.linalg.norm(ego_x), rel=1e-9)
    assert got[1] == ('can_bus', pytest.approx(7.25))
    assert got[2] == ('default', 3.0)
    # The raw CAN values survive in VAD's single-frame can_bus.
    np.testing.assert_allclose(
        dataset.get_data_info(1)['can_bus'][13:16], [7.2, 0.1, 0])


def _with_can_speed(infos, value):
    """Sample 1 gets a CAN record whose speed is ``value``."""
    infos[1]['can_bus'] = np.r_[np.zeros(7), [0.1, 0.0, 9.8],
                                np.zeros(3), [7.2, 0.1, 0.0], [0.0, 0.0]]
    infos[1]['gt_ego_lcf_feat'] = [7.2, 0.1, 0, 0, 0, 4.084, 1.85, value, 0]
    return infos


@pytest.mark.parametrize('value, reason', [
    (float('nan'), 'not finite'),
    (float('inf'), 'not finite'),
    (-5.0, 'negative'),
    (80.0, 'implausible'),
])
def test_unusable_can_speed_falls_back_and_says_why(tmp_path,
                                                    nuscenes_demo_dir,
                                                    nuscenes_demo_info, value,
                                                    reason):
    infos = _with_can_speed(
        _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                             nuscenes_demo_dir), value)
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path, dict(infos=infos, metadata={})))
    info = dataset.get_data_info(1)
    # Its neighbours are 0.5 s away: the pose speed (about 6 m/s) is used.
    assert info['speed_source'] == 'ego_pose'
    assert info['ego_speed'] == pytest.approx(6.0, abs=0.1)
    assert reason in info['speed_fallback']
    assert 'gt_ego_lcf_feat[7]' in info['speed_fallback']
    assert dataset.get_data_info(0)['speed_fallback'] == ''


def test_non_numeric_can_speed_is_an_error(tmp_path, nuscenes_demo_dir,
                                           nuscenes_demo_info):
    infos = _with_can_speed(
        _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                             nuscenes_demo_dir), '7.5')
    path = _write(tmp_path, dict(infos=infos, metadata={}))
    with pytest.raises(TypeError) as err:
        PaverNuScenesDataset(ann_file=path)
    msg = str(err.value)
    assert path in msg and infos[1]['token'] in msg
    assert "gt_ego_lcf_feat[7]" in msg and "'7.5'" in msg


def test_implausible_pose_speed_falls_back_to_default(tmp_path,
                                                      nuscenes_demo_dir,
                                                      nuscenes_demo_info):
    infos = _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                                 nuscenes_demo_dir)
    for i, info in enumerate(infos):  # 40 m per 0.5 s = 80 m/s
        info['ego2global_translation'] = np.array([40.0 * i, 0.0, 0.0])
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path, dict(infos=infos, metadata={})),
        default_speed=4.0)
    info = dataset.get_data_info(1)
    assert (info['speed_source'], info['ego_speed']) == ('default', 4.0)
    assert 'ego_pose implausible (80 m/s' in info['speed_fallback']


@pytest.mark.parametrize('speed', [-1.0, float('nan'), 60.0])
def test_bad_default_speed_is_refused(tmp_path, speed):
    with pytest.raises(ValueError, match='default_speed'):
        PaverNuScenesDataset(
            ann_file=str(tmp_path / 'x.pkl'), default_speed=speed)


@pytest.mark.parametrize(
    'content', [dict(infos=[], metadata={}),
                dict(metainfo={}, data_list=[])])
def test_empty_info_list_names_the_file(tmp_path, content):
    path = _write(tmp_path, content)
    with pytest.raises(ValueError, match='lists no samples') as err:
        PaverNuScenesDataset(ann_file=path)
    assert path in str(err.value)


def test_unknown_format_names_both(tmp_path):
    path = _write(tmp_path, dict(samples=[]))
    with pytest.raises(ValueError, match=r'(?s)infos.*data_list') as err:
        PaverNuScenesDataset(ann_file=path)
    assert path in str(err.value)
    with pytest.raises(ValueError, match='unknown info format'):
        PaverNuScenesDataset(ann_file=_write(tmp_path, [1, 2, 3], 'list.pkl'))


def test_missing_info_file(tmp_path):
    with pytest.raises(FileNotFoundError, match='nope.pkl'):
        PaverNuScenesDataset(ann_file=str(tmp_path / 'nope.pkl'))


@pytest.mark.parametrize('what', ['lidar', 'image'])
def test_missing_file_names_file_and_token(tmp_path, nuscenes_demo_dir,
                                           nuscenes_demo_info, what):
    info = copy.deepcopy(nuscenes_demo_info)
    sample = info['data_list'][0]
    if what == 'lidar':
        sample['lidar_points']['lidar_path'] = 'gone.pcd.bin'
    else:
        sample['images']['CAM_BACK']['img_path'] = 'gone.jpg'
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path, info), data_root=nuscenes_demo_dir)
    with pytest.raises(FileNotFoundError) as err:
        dataset.get_data_info(0)
    assert 'gone.' in str(err.value) and sample['token'] in str(err.value)


def test_missing_key_names_sample(tmp_path, nuscenes_demo_info):
    info = copy.deepcopy(nuscenes_demo_info)
    del info['data_list'][0]['images']['CAM_FRONT_LEFT']
    with pytest.raises(KeyError, match='CAM_FRONT_LEFT'):
        PaverNuScenesDataset(ann_file=_write(tmp_path, info))


def test_vad_paths_reroot_at_samples(tmp_path, nuscenes_demo_dir,
                                     nuscenes_demo_info):
    infos = _vad_infos_from_real(nuscenes_demo_info['data_list'][0],
                                 nuscenes_demo_dir)
    infos[0]['lidar_path'] = './data/nuscenes/samples/LIDAR_TOP/x.pcd.bin'
    dataset = PaverNuScenesDataset(
        ann_file=_write(tmp_path, dict(infos=infos[:1], metadata={})),
        data_root='/data/nus',
        check_files=False)
    assert dataset.get_data_info(
        0)['lidar_path'] == '/data/nus/samples/LIDAR_TOP/x.pcd.bin'
