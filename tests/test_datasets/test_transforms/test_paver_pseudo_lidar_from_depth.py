"""PaverPseudoLidarFromDepth: unprojection by hand, depth files, bad input,
and the evidence map of the demo scene from rendered depth against the LiDAR
one."""
import copy
import os.path as osp

import cv2
import numpy as np
import pytest
from mmengine.config import Config
from pyquaternion import Quaternion

from mmdet3d.registry import TRANSFORMS
from mmdet3d.structures.points import LiDARPoints
from projects.paver.datasets.transforms import (LidarEvidenceTransform,
                                                PaverPseudoLidarFromDepth)
from projects.paver.datasets.transforms.paver_pseudo_lidar_from_depth import (
    depth_path_for, load_depth, unproject_depth)
from projects.paver.structures import OCCUPIED, UNKNOWN, BEVGrid

PROJECT_ROOT = osp.dirname(
    osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))
PCR = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)
CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver',
                  'paver_vad-tiny_4xb4-cosine-20e_nus.py')
PSEUDO_CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver',
                         'paver_vad-tiny-pseudo-lidar_4xb4-cosine-20e_nus.py')
K = np.array([[1000.0, 0.0, 800.0], [0.0, 1000.0, 450.0], [0.0, 0.0, 1.0]])
# A forward-looking camera 1.5 m ahead of the LiDAR and 0.3 m below it:
# camera x = LiDAR x (right), camera y = -LiDAR z (down), camera z = LiDAR y.
CAM2LIDAR = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.5],
                      [0.0, -1.0, 0.0, -0.3], [0.0, 0.0, 0.0, 1.0]])
LIDAR2CAM = np.linalg.inv(CAM2LIDAR)
K_SMALL = np.diag([0.1, 0.1, 1.0]) @ K  # the same camera at 160 x 90


def _project(points: np.ndarray, cam2img: np.ndarray = K) -> np.ndarray:
    cam = (LIDAR2CAM[:3, :3] @ points.T + LIDAR2CAM[:3, 3:]).T
    uv = (cam2img @ cam.T).T
    return np.concatenate([uv[:, :2] / uv[:, 2:], cam[:, 2:]], 1)  # (u, v, z)


def test_unproject_by_hand():
    depth = np.full((900, 1600), np.nan, np.float32)
    depth[450, 800] = 10.0  # principal point: on the optical axis
    depth[450, 900] = 20.0  # 100 px right: x = 20 * 100 / 1000 = 2 m
    pts = unproject_depth(depth, K, LIDAR2CAM)
    # Row-major pixel order; LiDAR = camera centre + depth along +y.
    np.testing.assert_allclose(
        pts, [[0.0, 11.5, -0.3], [2.0, 21.5, -0.3]], atol=1e-5)
    # Range instead of z: the off-axis pixel's ray is longer than its z.
    pts_r = unproject_depth(depth, K, LIDAR2CAM, depth_is_range=True)
    np.testing.assert_allclose(pts_r[0], [0.0, 11.5, -0.3], atol=1e-5)
    np.testing.assert_allclose(
        pts_r[1],
        [20 * 0.1 / np.hypot(1, 0.1), 1.5 + 20 / np.hypot(1, 0.1), -0.3],
        atol=1e-4)
    # Half-pixel sample points move the ray by 0.5 px.
    pts_c = unproject_depth(depth, K, LIDAR2CAM, pixel_center=0.5)
    np.testing.assert_allclose(
        pts_c[0], [0.005, 11.5, -0.3 - 0.005], atol=1e-5)


def test_round_trip_stride_and_validity():
    rng = np.random.default_rng(0)
    depth = rng.uniform(1.0, 60.0, (90, 160)).astype(np.float32)
    depth[0, :] = 0.0  # no depth
    depth[5, 7] = np.inf
    depth[6, 7] = np.nan
    depth[7, 7] = 100.0  # beyond max_depth
    k = K_SMALL
    pts = unproject_depth(depth, k, LIDAR2CAM, max_depth=80.0)
    valid = np.isfinite(depth) & (depth >= 0.1) & (depth <= 80.0)
    assert pts.shape == (valid.sum(), 3) and pts.dtype == np.float32
    rows, cols = np.nonzero(valid)
    uvz = _project(pts.astype(np.float64), k)
    np.testing.assert_allclose(uvz[:, 0], cols, atol=2e-3)
    np.testing.assert_allclose(uvz[:, 1], rows, atol=2e-3)
    np.testing.assert_allclose(uvz[:, 2], depth[valid], rtol=1e-5)
    # Stride 4 keeps rows / columns 2, 6, 10, ...
    pts4 = unproject_depth(depth, k, LIDAR2CAM, stride=4, max_depth=80.0)
    uvz4 = _project(pts4.astype(np.float64), k)
    assert set(np.round(uvz4[:, 0]).astype(int)) == set(range(2, 160, 4))
    assert set(np.round(uvz4[:, 1]).astype(int)) == set(range(2, 90, 4))
    # Integer maps: 0 is no depth, depth_scale gives metres.
    mm = np.zeros((90, 160), np.uint16)
    mm[10, 20] = 12345
    p_mm = unproject_depth(mm, k, LIDAR2CAM, depth_scale=0.001)
    assert p_mm.shape == (1, 3)
    np.testing.assert_allclose(
        _project(p_mm.astype(np.float64), k)[0], [20, 10, 12.345], atol=1e-3)


def test_bad_arguments():
    with pytest.raises(ValueError, match=r'\(h, w\)'):
        unproject_depth(np.zeros((2, 3, 4)), K, LIDAR2CAM)
    with pytest.raises(ValueError, match='lidar2cam'):
        unproject_depth(np.zeros((2, 3)), K, np.eye(3))
    with pytest.raises(ValueError, match='stride'):
        PaverPseudoLidarFromDepth(stride=0)
    for high in (1.0, 5.0):  # an empty range too
        with pytest.raises(ValueError, match='min_depth'):
            PaverPseudoLidarFromDepth(min_depth=5.0, max_depth=high)
    with pytest.raises(ValueError, match='min_depth'):
        PaverPseudoLidarFromDepth(min_depth=-0.1)
    # 0 is a valid minimum (a float 0.0 is then a depth, see below).
    assert PaverPseudoLidarFromDepth(min_depth=0.0).min_depth == 0.0


def test_unprojection_edges_and_matrix_sizes(tmp_path):
    """A depth of exactly max_depth (80 m by default) is kept; a tall map
    (h > w) indexes its rows by its height; a (4, 4) intrinsics matrix is
    read as its (3, 3) block; stride 0 and a file without an extension are
    refused."""
    depth = np.full((90, 160), np.nan, np.float32)
    depth[10, 20] = 80.0
    depth[11, 20] = 80.5
    assert unproject_depth(depth, K_SMALL, LIDAR2CAM).shape == (1, 3)
    assert unproject_depth(
        depth, K_SMALL, LIDAR2CAM, max_depth=79.9).shape == (0, 3)
    # An integer map in metres: 1 is a depth of 1 m, only 0 is none.
    metres = np.zeros((90, 160), np.uint8)
    metres[45, 80] = 1
    np.testing.assert_allclose(
        unproject_depth(metres, K_SMALL, LIDAR2CAM, depth_scale=1.0),
        [[0.0, 2.5, -0.3]],
        atol=1e-6)
    rng = np.random.default_rng(1)
    tall = rng.uniform(1.0, 60.0, (160, 90)).astype(np.float32)
    pts = unproject_depth(tall, K_SMALL, LIDAR2CAM, stride=2)
    uvz = _project(pts.astype(np.float64), K_SMALL)
    rows, cols = np.mgrid[1:160:2, 1:90:2]
    np.testing.assert_allclose(uvz[:, 1], rows.ravel(), atol=2e-3)
    np.testing.assert_allclose(uvz[:, 0], cols.ravel(), atol=2e-3)
    viewpad = np.eye(4)
    viewpad[:3, :3] = K_SMALL
    np.testing.assert_array_equal(
        unproject_depth(tall, viewpad, LIDAR2CAM, stride=2), pts)
    step = PaverPseudoLidarFromDepth()
    np.testing.assert_array_equal(
        step.intrinsics_for(viewpad, (900, 1600), 'x.png'), K_SMALL)
    with pytest.raises(ValueError, match='stride must be >= 1, got 0'):
        unproject_depth(tall, K_SMALL, LIDAR2CAM, stride=0)
    bare = tmp_path / 'depthmap'
    bare.write_bytes(b'')
    with pytest.raises(ValueError, match='unsupported extension'):
        load_depth(str(bare))


def test_defaults_are_the_documented_ones():
    """Every 8th pixel, depths in [0.1, 80] m (the docstring's reasons),
    z depth at integer pixels, maps at nuScenes' 900 x 1600."""
    step = PaverPseudoLidarFromDepth()
    assert (step.stride, step.min_depth, step.max_depth) == (8, 0.1, 80.0)
    assert (step.pixel_center, step.depth_is_range) == (0.0, False)
    assert step.image_size == (900, 1600) and step.depth_scale == 0.001


def test_depth_path_rule():
    assert depth_path_for('/d/samples/CAM_FRONT/a.b.jpg', '.depth.png') == \
        '/d/samples/CAM_FRONT/a.b.depth.png'
    assert depth_path_for(
        '/d/samples/CAM_FRONT/x.jpg', '.npy',
        (('/samples/', '/depth/'), )) == '/d/depth/CAM_FRONT/x.npy'


def _write_camera(folder, name: str, depth_m: np.ndarray, fmt: str) -> dict:
    img_path = str(folder / f'{name}.jpg')
    if fmt == 'png':
        mm = np.where(np.isfinite(depth_m), np.round(depth_m * 1000), 0)
        cv2.imwrite(img_path[:-4] + '.depth.png', mm.astype(np.uint16))
    else:
        np.save(img_path[:-4] + '.depth.npy', depth_m.astype(np.float32))
    return dict(
        img_path=img_path,
        cam2img=K_SMALL.tolist(),
        lidar2cam=LIDAR2CAM.tolist())


def test_transform_on_depth_files(tmp_path):
    depth = np.full((90, 160), np.inf)
    depth[40:50, 70:90] = 8.0  # a wall 8 m ahead of the camera
    images = {
        'CAM_A': _write_camera(tmp_path, 'a', depth, 'png'),
        'CAM_B': _write_camera(tmp_path, 'b', depth, 'png')
    }
    t = TRANSFORMS.build(
        dict(type='PaverPseudoLidarFromDepth', stride=2, image_size=None))
    out = t(dict(images=copy.deepcopy(images)))
    pts = out['points']
    assert isinstance(pts, LiDARPoints) and pts.tensor.shape == (2 * 50, 5)
    arr = pts.tensor.numpy()
    np.testing.assert_allclose(arr[:, 1], 9.5, atol=1e-5)  # 1.5 + 8 m along +y
    assert np.all(arr[:, 3:] == 0)
    assert out['pseudo_lidar_counts'] == {'CAM_A': 50, 'CAM_B': 50}
    # Only one camera, a plain array, float metres in .npy files.
    images['CAM_B'] = _write_camera(tmp_path, 'b', depth, 'npy')
    t_b = PaverPseudoLidarFromDepth(
        depth_suffix='.depth.npy',
        depth_scale=1.0,
        cameras=('CAM_B', ),
        stride=2,
        image_size=None,
        as_lidar_points=False)
    out_b = t_b(dict(images=copy.deepcopy(images)))
    np.testing.assert_allclose(out_b['points'], arr[50:], atol=1e-5)
    assert 'PaverPseudoLidarFromDepth(' in repr(t_b) and 'stride=2' in repr(
        t_b)
    # A half-size map of a (90, 160) image: intrinsics scaled by 1/2, so
    # half-size pixel (c, r) is full-size image coordinate (2c, 2r).
    half = np.full((45, 80), 8.0)
    np.save(str(tmp_path / 'h.depth.npy'), half)
    t_h = PaverPseudoLidarFromDepth(
        depth_suffix='.depth.npy',
        depth_scale=1.0,
        stride=1,
        image_size=(90, 160))
    out_h = t_h(
        dict(images={
            'CAM_H': dict(images['CAM_A'], img_path=str(tmp_path / 'h.jpg'))
        }))
    uvz = _project(out_h['points'].tensor.numpy()[:, :3].astype(np.float64),
                   np.asarray(images['CAM_A']['cam2img']))
    np.testing.assert_allclose(uvz[:80, 0], np.arange(80) * 2.0, atol=2e-3)
    np.testing.assert_allclose(uvz[::80, 1], np.arange(45) * 2.0, atol=2e-3)
    np.save(str(tmp_path / 'h.depth.npy'), np.full((45, 40), 8.0))
    with pytest.raises(ValueError, match='uniform rescale'):
        t_h(
            dict(images={
                'CAM_H':
                dict(images['CAM_A'], img_path=str(tmp_path / 'h.jpg'))
            }))


def test_no_depth_gives_no_points_and_an_unknown_map(tmp_path):
    images = {
        'CAM_A': _write_camera(tmp_path, 'a', np.full((90, 160), np.inf),
                               'png')
    }
    out = PaverPseudoLidarFromDepth(image_size=None)(dict(images=images))
    assert out['points'].tensor.shape == (0, 5)
    emap = LidarEvidenceTransform(BEVGrid(PCR,
                                          (100, 100)))(out)['evidence_map']
    assert emap.shape == (100, 100) and np.all(emap == UNKNOWN)
    # No camera at all: an empty (0, 5) sweep as well, no counts.
    none = PaverPseudoLidarFromDepth(as_lidar_points=False)(dict(images={}))
    assert none['points'].shape == (0, 5)
    assert none['points'].dtype == np.float32
    assert none['pseudo_lidar_counts'] == {}


def test_missing_file_camera_or_key(tmp_path):
    images = {
        'CAM_A':
        dict(
            img_path=str(tmp_path / 'none.jpg'),
            cam2img=K.tolist(),
            lidar2cam=LIDAR2CAM.tolist())
    }
    with pytest.raises(FileNotFoundError, match='none.depth.png'):
        PaverPseudoLidarFromDepth()(dict(images=images))
    with pytest.raises(KeyError, match='CAM_FRONT'):
        PaverPseudoLidarFromDepth(cameras=('CAM_FRONT', ))(dict(images=images))
    with pytest.raises(KeyError, match='images'):
        PaverPseudoLidarFromDepth()(dict(points=None))
    (tmp_path / 'x.depth.bmp').write_bytes(b'')
    with pytest.raises(ValueError, match='unsupported extension'):
        PaverPseudoLidarFromDepth(depth_suffix='.depth.bmp')(
            dict(images={
                'CAM_A':
                dict(images['CAM_A'], img_path=str(tmp_path / 'x.jpg'))
            }))


# ------------------------------------------------------------ the demo scene
def _box_cells(meta: dict,
               frame: int,
               grid: BEVGrid,
               margin: float = 0.35) -> np.ndarray:
    """Cells whose centre lies in an annotated box footprint grown by
    ``margin`` (m): half a Tiny cell diagonal, since returns on a box face
    can fall in a cell whose centre is just outside the box."""
    x, y = grid.cell_centers()
    lidar2ego = np.asarray(meta['calibration']['LIDAR_TOP']['sensor2ego'])
    global2lidar = np.linalg.inv(
        np.asarray(meta['frames'][frame]['ego2global']) @ lidar2ego)
    cells = np.zeros(grid.bev_hw, bool)
    for inst in meta['instances']:
        width, length, _ = inst['size']
        for ann in inst['annotations']:
            if ann['frame'] != frame:
                continue
            c = global2lidar[:3, :3] @ ann['translation'] + global2lidar[:3, 3]
            rot = global2lidar[:3, :3] @ Quaternion(
                ann['rotation']).rotation_matrix
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            lx = np.cos(yaw) * (x - c[0]) + np.sin(yaw) * (y - c[1])
            ly = -np.sin(yaw) * (x - c[0]) + np.cos(yaw) * (y - c[1])
            cells |= (np.abs(lx) <= length / 2 + margin) & (
                np.abs(ly) <= width / 2 + margin)
    return cells


def _dilate(mask: np.ndarray) -> np.ndarray:
    """Cells within one cell (8-neighbourhood) of a True cell."""
    pad = np.pad(mask, 1)
    h, w = mask.shape
    return np.any([pad[a:a + h, b:b + w] for a in range(3) for b in range(3)],
                  0)


def test_demo_pseudo_lidar_reproduces_lidar_obstacles(demo_scene):
    """Tolerance: >= 90 % of the LiDAR-OCCUPIED cells on annotated boxes lie
    within one cell (8-neighbourhood) of a pseudo-LiDAR OCCUPIED cell.
    Measured with the config's stride 8 on the tests' val split (two
    scenes of 2 keyframes, tests/conftest.py; printed by this test with
    -s): 94.7 %. The misses are geometry, not error: the LiDAR sits 0.3 m
    above the cameras and sees the upper part of vehicles over nearer ones,
    and close beside the car lies the gap between the side cameras' fields
    of view. One cell because
    the cameras are triggered up to 43 ms before the sweep (moving boxes
    shift by up to 0.3 m, one Tiny cell in x) and box faces seen at other
    angles end in neighbouring cells."""
    from mmdet3d.registry import DATASETS
    root, meta, infos = demo_scene['root'], demo_scene['meta'], demo_scene[
        'infos_val']
    dataset = DATASETS.build(
        dict(
            type='PaverNuScenesDataset',
            ann_file=infos,
            data_root=root,
            pipeline=[]))
    frame_of = {fr['sample_token']: k for k, fr in enumerate(meta['frames'])}
    # The LiDAR steps of the main config against the pseudo-LiDAR config's.
    steps, built = {}, {}
    for path in (CONFIG, PSEUDO_CONFIG):
        val = Config.fromfile(path).val_dataloader.dataset
        for step in val.pipeline:
            steps.setdefault(step['type'], []).append(step)
        # As the dataset builds them: with the model's grid.
        val_set = DATASETS.build(dict(val, lazy_init=True))
        for step in val_set.pipeline.transforms:
            built.setdefault(type(step).__name__, step)
    load = built['PaverLoadPointsFromFile']
    pseudo = built['PaverPseudoLidarFromDepth']
    evidence_cfg, evidence_cfg_pseudo = steps['LidarEvidenceTransform']
    # the rest of the pipeline unchanged
    assert evidence_cfg == evidence_cfg_pseudo
    evidence = built['LidarEvidenceTransform']
    grid = evidence.bev_grid
    n_lidar = n_hit = n_pseudo = n_pseudo_hit = 0
    agree = []
    for idx in range(len(dataset)):
        info = dataset.get_data_info(idx)
        e_lidar = evidence(load(copy.deepcopy(info)))['evidence_map']
        out = pseudo(copy.deepcopy(info))
        assert sum(out['pseudo_lidar_counts'].values()) == len(
            out['points']) > 50000
        e_pseudo = evidence(out)['evidence_map']
        boxes = _box_cells(meta, frame_of[info['token']], grid)
        occ_l, occ_p = (e_lidar == OCCUPIED) & boxes, (e_pseudo
                                                       == OCCUPIED) & boxes
        n_lidar += occ_l.sum()
        n_hit += (occ_l & _dilate(e_pseudo == OCCUPIED)).sum()
        n_pseudo += occ_p.sum()
        n_pseudo_hit += (occ_p & _dilate(e_lidar == OCCUPIED)).sum()
        agree.append((e_lidar == e_pseudo).mean())
    val_frames = [f for f in meta['frames'] if f['split'] == 'val']
    assert len(dataset) == len(val_frames) and n_lidar > 50 * len(dataset)
    recall, precision = n_hit / n_lidar, n_pseudo_hit / n_pseudo
    assert recall >= 0.90, f'LiDAR box cells reproduced: {recall:.3f}'
    # Measured 97.3 % (93.5 % on the single-scene demo): the cameras also
    # see box sides the LiDAR does not.
    assert precision >= 0.85, \
        f'pseudo box cells near LiDAR ones: {precision:.3f}'
    # Whole maps (unknown / free / occupied) agree on most cells (98.0-99.0 %
    # per val frame; 93.2-97.7 % on the single-scene demo).
    assert min(agree) >= 0.9, agree
    print(f'pseudo-LiDAR: recall@1 {recall:.4f}, precision@1 {precision:.4f}, '
          f'map agreement {np.round(agree, 4).tolist()}')


def test_load_depth_drops_only_a_trailing_channel_of_one(tmp_path):
    for shape, want in (((4, 5, 1), (4, 5)), ((4, 1), (4, 1)), ((4, 5, 3),
                                                                (4, 5, 3))):
        path = str(tmp_path / 'd.npy')
        np.save(path, np.ones(shape, np.float32))
        assert load_depth(path).shape == want, shape
    path = str(tmp_path / 'd.npz')
    np.savez(path, depth=np.full((4, 5), 2.5, np.float32))
    np.testing.assert_array_equal(load_depth(path), np.full((4, 5), 2.5))


def test_stride_samples_centred_pixels_and_zero_means_no_depth():
    """Stride 2 reads rows and columns 1, 3, 5, ...; an integer 0 is "no
    depth" even with min_depth 0, a float 0.0 is a depth."""
    k = np.array([[10.0, 0, 4.0], [0, 10.0, 3.0], [0, 0, 1]])
    cols, rows = np.meshgrid(np.arange(8), np.arange(6))
    depth = (10 * rows + cols + 1).astype(np.uint16)  # 1 to 58 m
    pts = unproject_depth(depth, k, np.eye(4), stride=2, depth_scale=1.0)
    assert sorted(pts[:, 2].tolist()) == sorted(
        depth[1::2, 1::2].astype(float).ravel().tolist())
    depth[1, 1] = 0
    pts = unproject_depth(
        depth, k, np.eye(4), stride=2, depth_scale=1.0, min_depth=0.0)
    assert len(pts) == 3 * 4 - 1
    flat = depth.astype(np.float32)
    pts = unproject_depth(
        flat, k, np.eye(4), stride=2, depth_scale=1.0, min_depth=0.0)
    assert len(pts) == 3 * 4 and (pts[:, 2] == 0).sum() == 1
