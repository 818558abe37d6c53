"""Pseudo-LiDAR depth audit on a tiny frame written here.

Two samples (two scenes), six 64 x 48 cameras at the LiDAR origin looking
out every 60 degrees. LiDAR points are placed on pixel centres at chosen
camera depths z; each camera's depth map (uint16 mm, as
``PaverPseudoLidarFromDepth`` reads ``<image>.depth.png``) holds round(1.1 z
mm) at those pixels, 0 (no depth) at a tenth of them, and the sweep also
holds points beyond the 80 m valid range. The audit must then give AbsRel
0.1, SILog 0 and delta1 1 up to the millimetre rounding, coverage 0.9.
"""
import io
import json
import os
import os.path as osp
import pickle
import sys
import warnings

import cv2
import numpy as np
import pytest
from mmengine.config import Config

from projects.paver.analysis.inputs import depth_audit as audit
from projects.paver.structures import VAD_CAMERA_ORDER
from tests.conftest import PROJECT_ROOT, load_tool

CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver',
                  'paver_vad-tiny-pseudo-lidar_4xb4-cosine-20e_nus.py')
H, W = 48, 64
#: 53 degrees horizontal field of view: the 60-degree-apart cameras do not
#: overlap, so every point is seen by its own camera only.
K = np.array([[64.0, 0, 32.0], [0, 64.0, 24.0], [0, 0, 1]])
#: Camera -> LiDAR rotation of a camera looking along LiDAR +y (camera x
#: right, y down, z forward; LiDAR x right, y forward, z up).
FORWARD = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
SCALE = 1.1


def _cam2lidar(i):
    a = np.deg2rad(60.0 * i)
    yaw = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a),
                                                 np.cos(a), 0], [0, 0, 1]])
    return yaw @ FORWARD


def _write_sample(root, s, rng, scale=SCALE):
    """One sample: six images, depth maps and a sweep; returns its info."""
    cams, points = {}, []
    for i, cam in enumerate(VAD_CAMERA_ORDER):
        rows, cols = np.mgrid[2:H:4, 3:W:4]
        rows, cols = rows.ravel(), cols.ravel()
        z = rng.uniform(2.0, 55.0, size=rows.size)
        depth = np.zeros((H, W), dtype=np.uint16)
        depth[rows, cols] = np.round(scale * z * 1000).astype(np.uint16)
        depth[rows[::10], cols[::10]] = 0  # no depth there: coverage 0.9
        name = f'{cam}_{s}'
        folder = osp.join(root, 'samples', cam)
        cv2.imwrite(
            osp.join(folder, name + '.jpg'), np.zeros((H, W, 3), np.uint8))
        cv2.imwrite(osp.join(folder, name + '.depth.png'), depth)
        ray = np.linalg.inv(K) @ np.stack([cols, rows, np.ones(rows.size)])
        pts_cam = np.concatenate([(ray * z).T, ray[:, :3].T * 100.0])
        points.append(pts_cam @ _cam2lidar(i).T)  # beyond 80 m: 3 rays
        cams[cam] = dict(
            data_path=osp.join(folder, name + '.jpg'),
            sensor2lidar_rotation=_cam2lidar(i),
            sensor2lidar_translation=np.zeros(3),
            cam_intrinsic=K)
    sweep = np.zeros((sum(len(p) for p in points), 5), np.float32)
    sweep[:, :3] = np.concatenate(points)
    lidar_path = osp.join(root, 'samples', 'LIDAR_TOP', f'sweep_{s}.bin')
    sweep.tofile(lidar_path)
    return dict(
        token=f'tok{s}',
        scene_token=f'scene{s}',
        timestamp=1_000_000 * s,
        lidar_path=lidar_path,
        lidar2ego_rotation=[1.0, 0, 0, 0],
        lidar2ego_translation=[0.0, 0, 1.8],
        ego2global_rotation=[1.0, 0, 0, 0],
        ego2global_translation=[0.0, 10.0 * s, 0],
        cams=cams)


def _make_frames(tmp_path, scale=SCALE):
    """Two samples whose depth maps are ``scale`` times the LiDAR depth."""
    root = str(tmp_path / 'nus')
    for cam in VAD_CAMERA_ORDER + ('LIDAR_TOP', ):
        (tmp_path / 'nus' / 'samples' / cam).mkdir(parents=True)
    rng = np.random.default_rng(0)
    infos = [_write_sample(root, s, rng, scale) for s in range(2)]
    with open(osp.join(root, 'infos.pkl'), 'wb') as f:
        pickle.dump(dict(infos=infos, metadata=dict(version='tiny')), f)
    return root


@pytest.fixture
def tiny_frames(tmp_path):
    return _make_frames(tmp_path)


def _options(root, image_size=(H, W)):
    # The pseudo-LiDAR step is the pipeline's third.
    return {
        'train_dataloader.dataset.data_root': root,
        'train_dataloader.dataset.ann_file': 'infos.pkl',
        'train_dataloader.dataset.pipeline.2.image_size': image_size,
    }


def _config(root, **kwargs):
    cfg = Config.fromfile(CONFIG)
    cfg.merge_from_dict(_options(root, **kwargs))
    return cfg


def test_metric_definitions_by_hand():
    gt = np.array([1.0, 2.0, 4.0, 10.0])
    exact = audit.metrics_from_sums(audit.depth_statistics(1.1 * gt, gt))
    assert exact['abs_rel'] == pytest.approx(0.1)
    assert exact['silog'] == pytest.approx(0.0, abs=1e-5)
    assert exact['rmse'] == pytest.approx(np.sqrt(np.mean((0.1 * gt)**2)))
    assert exact['delta1'] == 1.0
    # 1.5 and 1 / 1.5 are within 1.25^2 = 1.5625, 1.8 only within
    # 1.25^3 = 1.953, 2.2 within none (though within 1.25^4).
    pred = np.array([1.5, 2 / 1.5, 7.2, 22.0])
    m = audit.metrics_from_sums(audit.depth_statistics(pred, gt))
    assert (m['delta1'], m['delta2'], m['delta3']) == (0.0, 0.5, 0.75)
    assert m['abs_rel'] == pytest.approx((0.5 + 1 / 3 + 0.8 + 1.2) / 4)
    # The thresholds are strict: a ratio of exactly 1.25^3 (1.953125, exact
    # in binary) is outside delta3, as 1.25^2 is outside delta2 and 1.25
    # outside delta1.
    edge = audit.depth_statistics(
        np.array([1.953125, 1.5625, 1.25]), np.array([1.0, 1.0, 1.0]))
    assert edge[5:].tolist() == [0.0, 1.0, 2.0]
    g = np.log(pred / gt)
    assert m['silog'] == pytest.approx(100 * np.sqrt(np.var(g)))
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no 0 / 0 on the way
        assert np.isnan(audit.metrics_from_sums(np.zeros(8))['abs_rel'])
    one = audit.metrics_from_sums(
        audit.depth_statistics(np.array([1.1]), np.array([1.0])))
    assert one['abs_rel'] == pytest.approx(0.1) and one['delta1'] == 1.0
    # Three equal log ratios: their variance rounds to -5.6e-17, read as 0.
    three = np.full(3, 3.0)
    assert audit.metrics_from_sums(audit.depth_statistics(
        2.0 * three, three))['silog'] == 0.0


def test_projection_keeps_the_nearest_point_per_pixel():
    # Pixel (col 10, row 20) at depths 5 and 3, pixel (col 0, row 0) at 7,
    # one point behind the camera, one outside the image.
    ray = np.linalg.inv(K) @ np.array([[10, 10, 0, 10, 500],
                                       [20, 20, 0, 20, 5], [1, 1, 1, 1, 1]])
    cam = (ray * np.array([5.0, 3.0, 7.0, -4.0, 6.0])).T
    lidar2cam = np.eye(4)
    lidar2cam[:3, :3] = FORWARD.T
    rows, cols, depth = audit.project_lidar_depth(cam @ FORWARD.T, lidar2cam,
                                                  K, (H, W))
    assert rows.tolist() == [0, 20] and cols.tolist() == [0, 10]
    assert depth == pytest.approx([7.0, 3.0])
    # Range instead of z: the distance to the camera centre.
    _, _, rng = audit.project_lidar_depth(
        cam @ FORWARD.T, lidar2cam, K, (H, W), depth_is_range=True)
    assert rng[1] == pytest.approx(np.linalg.norm(cam[1]))
    # Points with more columns (x, y, z, intensity, ring) project by the
    # first three.
    wide = np.concatenate([cam @ FORWARD.T, np.ones((5, 2))], axis=1)
    rows5, cols5, depth5 = audit.project_lidar_depth(wide, lidar2cam, K,
                                                     (H, W))
    assert (rows5.tolist(), cols5.tolist()) == ([0, 20], [0, 10])
    assert depth5 == pytest.approx([7.0, 3.0])
    # A camera off the LiDAR origin: cam = R p + t.
    shifted = lidar2cam.copy()
    shifted[:3, 3] = (0.5, -0.2, 1.0)
    lidar = (cam[:2] - shifted[:3, 3]) @ shifted[:3, :3]  # R^T (cam - t)
    rows_t, cols_t, depth_t = audit.project_lidar_depth(
        lidar, shifted, K, (H, W))
    assert (rows_t.tolist(), cols_t.tolist()) == ([20], [10])
    assert depth_t == pytest.approx([3.0])
    # Rows 0 .. H - 1 and columns 0 .. W - 1 only.
    edges = np.linalg.inv(K) @ np.array([[10, W, -1, 10, 10, W - 1],
                                         [H, 20, 20, -1, H - 1, 20],
                                         [1, 1, 1, 1, 1, 1]])
    rows, cols, _ = audit.project_lidar_depth((edges * 5.0).T @ FORWARD.T,
                                              lidar2cam, K, (H, W))
    assert (rows.tolist(), cols.tolist()) == ([20, H - 1], [W - 1, 10])
    # Points nearer than 0.1 m (the default min_depth) are left out.
    near = np.linalg.inv(K) @ np.array([[10, 12], [20, 20], [1, 1]])
    rows, cols, _ = audit.project_lidar_depth(
        (near * np.array([0.05, 0.1])).T @ FORWARD.T, lidar2cam, K, (H, W))
    assert (rows.tolist(), cols.tolist()) == ([20], [12])
    # Pixel-centre sampling: image point (10.5, 20.5) is pixel (10, 20).
    centre = np.linalg.inv(K) @ np.array([10.5, 20.5, 1.0]) * 6.0
    rows, cols, _ = audit.project_lidar_depth(
        centre[None] @ FORWARD.T, lidar2cam, K, (H, W), pixel_center=0.5)
    assert (rows.tolist(), cols.tolist()) == ([20], [10])


def test_depth_at_0_3_of_the_lidar_is_outside_every_delta(tmp_path):
    """Maps at 0.3 x LiDAR depth: every ratio is 3.33, beyond 1.25^3, so
    all three deltas are 0 (and the audit still reports)."""
    report = audit.run_depth_audit(
        _config(_make_frames(tmp_path, 0.3)), num_bootstrap=20)
    assert report['num_pixels'] > 0
    assert report['delta1'] == report['delta2'] == report['delta3'] == 0.0
    assert report['abs_rel'] == pytest.approx(0.7, abs=3e-3)


def test_depth_times_1_1_gives_abs_rel_0_1(tiny_frames):
    report = audit.run_depth_audit(_config(tiny_frames), num_bootstrap=50)
    # 12 x 16 points per camera, every 10th of them without depth.
    per_cam = 12 * 16 - len(range(0, 12 * 16, 10))
    assert report['num_frames'] == 2 and report['num_scenes'] == 2
    assert report['num_pixels'] == 2 * 6 * per_cam
    assert report['coverage'] == pytest.approx(per_cam / (12 * 16))
    # Millimetre rounding of 1.1 z >= 2.2 m: at most 0.5 / 2200 relative.
    assert report['abs_rel'] == pytest.approx(0.1, abs=3e-4)
    assert report['silog'] == pytest.approx(0.0, abs=0.02)
    assert report['delta1'] == report['delta2'] == report['delta3'] == 1.0
    lo, hi = report['abs_rel_ci']
    assert 0.0997 < lo <= report['abs_rel'] <= hi < 0.1003
    assert report['valid_range'] == [0.1, 80.0]
    assert set(report['per_camera']) == set(VAD_CAMERA_ORDER)
    assert all(c['num_pixels'] == 2 * per_cam
               for c in report['per_camera'].values())
    assert [(b['low'], b['high']) for b in report['by_distance']
            ] == list(zip(audit.DISTANCE_BINS, audit.DISTANCE_BINS[1:]))
    near = report['by_distance'][0]
    assert (near['low'], near['high']) == (0.0, 5.0) and near['num_pixels'] > 0
    assert sum(b['num_pixels']
               for b in report['by_distance']) == report['num_pixels']
    text = audit.format_depth_audit(report)
    assert '95 % scene-bootstrap interval' in text and 'CAM_BACK_LEFT' in text


def test_tool_writes_json_with_the_issue_keys(tiny_frames, tmp_path):
    out = tmp_path / 'audit.json'
    options = [f'{k}={v}' for k, v in _options(tiny_frames).items()]
    options[-1] = options[-1].replace(' ', '')
    load_tool('analysis/depth_audit').main([
        CONFIG, '--max-samples', '1', '--num-bootstrap', '20', '--out',
        str(out), '--cfg-options', *options
    ])
    with open(out) as f:
        report = json.load(f)
    for key in ('abs_rel', 'rmse', 'silog', 'delta1', 'delta2', 'delta3'):
        assert np.isfinite(report[key]), key
        assert len(report[f'{key}_ci']) == 2, key
    assert report['num_frames'] == 1 and report['num_pixels'] > 0
    assert (tmp_path / 'audit.png').stat().st_size > 0


def test_missing_depth_maps_are_counted(tiny_frames):
    first = osp.join(tiny_frames, 'samples', 'CAM_FRONT',
                     'CAM_FRONT_0.depth.png')
    for s in (0, 1):
        os.remove(first.replace('_0.', f'_{s}.'))
    with pytest.raises(
            audit.DepthAuditError,
            match=r'2 of 12 depth maps are missing .*first: '
            f'{first}'):
        audit.run_depth_audit(_config(tiny_frames))


def test_depth_map_of_another_size_names_both(tiny_frames):
    path = osp.join(tiny_frames, 'samples', 'CAM_BACK', 'CAM_BACK_1.depth.png')
    cv2.imwrite(path, np.ones((24, 30), np.uint16))
    with pytest.raises(
            audit.DepthAuditError,
            match=r'CAM_BACK_1.depth.png is 24 x 30 .* is 48 x 64'):
        audit.run_depth_audit(_config(tiny_frames, image_size=None))
    # With the config's image_size too: 24 / 48 and 30 / 64 are no one
    # rescale of the image.
    with pytest.raises(
            audit.DepthAuditError,
            match=r'CAM_BACK_1.depth.png is 24 x 30 .* is 48 x 64'):
        audit.run_depth_audit(_config(tiny_frames))
    # A uniform rescale of the image (half size) is read.
    cv2.imwrite(path, np.full((24, 32), 5000, np.uint16))
    half = audit.run_depth_audit(_config(tiny_frames), num_bootstrap=20)
    assert half['num_frames'] == 2 and half['num_pixels'] > 0
    # The config's image_size must be the images' own.
    with pytest.raises(
            audit.DepthAuditError, match=r'is 48 x 64 .* \(900, 1600\)'):
        audit.run_depth_audit(_config(tiny_frames, image_size=(900, 1600)))


def _one_camera_frame(z, depth_of):
    """An info with CAM_FRONT (K, looking along LiDAR +y) seeing one LiDAR
    point per entry of ``z`` (camera depth, m) on its own pixel, the depth
    map there ``depth_of(z)`` (nan elsewhere), and CAM_BACK seeing none;
    with the stub depth source ``_frame_sums`` reads."""
    from types import SimpleNamespace
    cols = 4 + 2 * np.arange(len(z))
    rows = np.full(len(z), 10)
    ray = np.linalg.inv(K) @ np.stack([cols, rows, np.ones(len(z))])
    points = (ray * np.asarray(z)).T @ FORWARD.T  # camera -> LiDAR
    depth = np.full((H, W), np.nan)
    depth[rows, cols] = depth_of(np.asarray(z))
    lidar2cam = np.eye(4)
    lidar2cam[:3, :3] = FORWARD.T
    behind = np.eye(4)
    behind[:3, :3] = -FORWARD.T  # looking along -y: sees none of them
    info = dict(
        token='t0',
        scene_token='s0',
        images={
            'CAM_FRONT':
            dict(img_path='front', cam2img=K, lidar2cam=lidar2cam),
            'CAM_BACK': dict(img_path='back', cam2img=K, lidar2cam=behind)
        })
    step = SimpleNamespace(
        min_depth=0.1,
        max_depth=80.0,
        cameras=('CAM_FRONT', 'CAM_BACK'),
        pixel_center=False,
        depth_is_range=False,
        depth_suffix='.depth.png',
        path_replace=(),
        depth_scale=0.001)
    source = SimpleNamespace(step=step, read=lambda path, k: (depth, k))
    return info, points, source, step


def test_valid_range_and_distance_bins_at_their_edges():
    """Points at 0.05 and 90 m are out of the [0.1, 80] m range; 0.1 and
    80 m are in it, 80 m in the last distance bin; a camera without
    LiDAR pixels has coverage 0. The depth map says 1.1 z, at 20 m 3 z
    (beyond 1.25^3: compared, and counted in the coverage)."""
    z = [0.05, 0.1, 4.0, 20.0, 75.0, 80.0, 90.0]
    info, points, source, step = _one_camera_frame(
        z, lambda d: np.where(d == 20.0, 3.0, 1.1) * d)
    bins = list(audit.DISTANCE_BINS)
    frame = audit._frame_sums(info, points, source, np.asarray(bins))
    assert frame.lidar_pixels.tolist() == [5, 0]
    assert frame.sums[0, 0] == 5 and frame.sums[1, 0] == 0
    counts = frame.bins[:, 0].tolist()
    # [0, 5), [20, 25) and [70, 80].
    assert counts == [2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 2], counts
    report = audit._report([frame], step.cameras, step, bins, 20, 0, 'here')
    assert report['num_pixels'] == 5 and report['coverage'] == 1.0
    assert report['delta3'] == 4 / 5
    assert report['per_camera']['CAM_BACK']['coverage'] == 0.0
    front = report['per_camera']['CAM_FRONT']
    assert front['num_pixels'] == 5 and front['coverage'] == 1.0
    assert [(b['low'], b['high'])
            for b in report['by_distance']] == list(zip(bins, bins[1:]))
    assert sum(b['num_pixels'] for b in report['by_distance']) == 5
    # Predictions clipped to the range: 1.1 z at 0.1 and 4 m, 3 z at 20 m,
    # 80 m (not 82.5) at 75 m, 80 m (not 88) at 80 m.
    assert report['abs_rel'] == pytest.approx(
        (0.1 + 0.1 + 2.0 + 5 / 75 + 0) / 5)


def test_one_lidar_pixel_and_none_in_range():
    # One pixel, predicted exactly: a report (abs_rel 0), coverage 1.
    _, _, _, step = _one_camera_frame([4.0], lambda d: d)
    one = audit.depth_statistics(np.array([2.0]), np.array([2.0]))
    bins = np.zeros((len(audit.DISTANCE_BINS) - 1, 8))
    bins[0] = one
    frame = audit.FrameDepth('t0', 's0', np.stack([one, np.zeros(8)]),
                             np.array([1.0, 0.0]), bins)
    report = audit._report([frame], step.cameras, step,
                           list(audit.DISTANCE_BINS), 20, 0, 'here')
    assert (report['num_pixels'], report['abs_rel']) == (1, 0.0)
    assert report['per_camera']['CAM_FRONT']['coverage'] == 1.0
    info, points, source, step = _one_camera_frame([90.0], lambda d: d)
    frame = audit._frame_sums(info, points, source,
                              np.asarray(audit.DISTANCE_BINS))
    with pytest.raises(
            audit.DepthAuditError,
            match=r'here: no LiDAR pixel within \[0.1, 80.0\] m has a depth'):
        audit._report([frame], step.cameras, step, list(audit.DISTANCE_BINS),
                      20, 0, 'here')


def test_distance_bins_are_the_documented_ones():
    assert audit.DISTANCE_BINS == (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0,
                                   40.0, 50.0, 60.0, 70.0, 80.0)


def test_sample_indices_spread_over_the_split():
    assert audit.sample_indices(10, 4).tolist() == [0, 3, 6, 9]
    assert audit.sample_indices(5, None).tolist() == [0, 1, 2, 3, 4]


class _Live(io.StringIO):
    """A stdout that records the text written up to each flush."""

    def __init__(self):
        super().__init__()
        self.flushed, self._seen = [], 0

    def flush(self):
        text = self.getvalue()
        if len(text) > self._seen:
            self.flushed.append(text[self._seen:])
            self._seen = len(text)


def test_table_rows_and_progress(tiny_frames, capsys, monkeypatch):
    live = _Live()
    monkeypatch.setattr(sys, 'stdout', live)
    report = audit.run_depth_audit(
        _config(tiny_frames), num_bootstrap=20, log_every=1)
    monkeypatch.undo()
    assert live.getvalue().splitlines()[-2:] == [
        '1 / 2 samples', '2 / 2 samples'
    ]
    # Each progress line is flushed as it is printed (seen live in a pipe).
    assert live.flushed[-2:] == ['1 / 2 samples\n', '2 / 2 samples\n']
    # Every second sample: the second only; every third: none of two.
    audit.run_depth_audit(_config(tiny_frames), num_bootstrap=20, log_every=2)
    assert capsys.readouterr().out.splitlines()[-1:] == ['2 / 2 samples']
    audit.run_depth_audit(_config(tiny_frames), num_bootstrap=20, log_every=3)
    assert ' samples' not in capsys.readouterr().out
    with pytest.raises(audit.DepthAuditError, match='has no sample to audit'):
        audit.run_depth_audit(_config(tiny_frames), max_samples=0)
    # No progress lines unless asked for; 1000 resamples, seed 0 by default.
    quiet = audit.run_depth_audit(_config(tiny_frames))
    assert ' samples' not in capsys.readouterr().out
    assert (quiet['num_bootstrap'], quiet['seed']) == (1000, 0)
    lines = audit.format_depth_audit(report).splitlines()
    # 2 x 6 x 172 pixels, 172 of the 192 LiDAR pixels of each map.
    assert lines[0] == ('Pseudo-LiDAR depth against LiDAR: 2 frames, 2 '
                        'scenes, 2064 pixels (LiDAR depth 0.1-80 m; coverage '
                        '89.6 % of the LiDAR pixels)')
    for key in audit.METRICS:
        low, high = report[f'{key}_ci']
        assert (f'{key:<8} {report[key]:9.4f}   [{low:.4f}, {high:.4f}]'
                in lines), key
