"""tools/visualize_targets.py on the real frame: a picture and its figures."""
import glob
import os.path as osp

import cv2
import numpy as np
import pytest

from tests.conftest import load_tool

vis = load_tool('visualize_targets')


def test_real_frame_picture_and_stats(nuscenes_demo_dir, tmp_path):
    info, = glob.glob(osp.join(nuscenes_demo_dir, '*.pkl'))
    sample, = vis.load_samples(info, nuscenes_demo_dir)
    sample['ego_speed'], sample['speed_source'] = 7.5, 'given'
    results = vis.run_targets(sample, vis.target_steps((100, 100)))
    out = str(tmp_path / 'real.png')
    stats = vis.render_sample(results, out, vis.raw_boxes(info).get(results['token']),
                              camera=True)
    mask, valid = results['corridor_mask'], results['target_valid']
    assert stats['coverage'] == pytest.approx(mask.mean())
    assert stats['valid'] == pytest.approx(valid.mean())
    assert stats['risk'] == pytest.approx(results['risk_target'][valid].mean())
    # Every corridor cell lies ahead of the ego: LiDAR y > 0 there.
    rows = np.nonzero(mask)[0]
    assert stats['forward'] == 1.0 and rows.min() >= 50
    img = cv2.imread(out)
    assert img.shape == (960, 1200, 3)  # 15 x 12 inches at 80 dpi, camera beside
    # The three evidence colours and the corridor tint are all in the picture.
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert {(154, 154, 154), (255, 255, 255), (17, 17, 17)} <= colours
