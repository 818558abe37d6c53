"""PaverOccMetric on hand-made predictions: exact IoU, mIoU, accuracy, the
constant predictor, Occ3D's free class and masks."""
import math

import numpy as np
import pytest
import torch

from projects.paver.evaluation import PaverOccMetric
from projects.paver.evaluation.paver_occ_metric import (confusion,
                                                        iou_from_confusion)
from tests.test_evaluation.test_paver_metric import record_log


def _sample(pred, gt, mask):
    shape = (1, 1, len(pred))  # (H, W, Z)
    return dict(
        pred_occ=dict(
            labels=torch.tensor(pred, dtype=torch.uint8).view(shape),
            gt_labels=torch.tensor(gt, dtype=torch.uint8).view(shape),
            gt_mask=torch.tensor(mask).view(shape)))


def _evaluate(metric, samples):
    metric.process({}, samples)
    return metric.compute_metrics(metric.results)


def test_evidence_iou_accuracy_and_constant_predictor():
    """Scored (gt, pred): (0, 0) x 2, (0, 1), (1, 1), (1, 0); the masked
    last voxel (1, 1) would add a true positive if it counted."""
    samples = [
        _sample([0, 0, 1], [0, 0, 0], [True] * 3),
        _sample([1, 0, 1], [1, 1, 1], [True, True, False]),
    ]
    out = _evaluate(PaverOccMetric(target='evidence'), samples)
    assert out['iou_free'] == pytest.approx(2 / 4)
    assert out['iou_occupied'] == pytest.approx(1 / 3)
    assert out['miou'] == pytest.approx((1 / 2 + 1 / 3) / 2)
    assert out['acc'] == pytest.approx(3 / 5)
    # Always 'free' (3 of 5): its IoU 3/5, occupied 0.
    assert out['iou_free_const'] == pytest.approx(3 / 5)
    assert out['iou_occupied_const'] == 0.0
    assert out['miou_const'] == pytest.approx(0.3)
    assert out['acc_const'] == pytest.approx(3 / 5)
    assert (out['num_voxels'], out['num_samples']) == (5, 2)
    assert 'iou_geo' not in out


def test_occ3d_miou_excludes_free_and_uses_the_camera_mask():
    """Scored: (1, 1), (1, 2), (17, 17), (17, 1); gt 255 is skipped as by
    Occ3D's hist_info, the voxel outside mask_camera is not scored."""
    samples = [
        _sample([1, 2, 17, 1, 2, 0], [1, 1, 17, 17, 2, 255],
                [True, True, True, True, False, True])
    ]
    out = _evaluate(PaverOccMetric(target='occ3d'), samples)
    assert out['iou_car'] == pytest.approx(1 / 3)
    assert out['iou_truck'] == 0.0
    assert out['iou_free'] == pytest.approx(1 / 2)
    assert math.isnan(out['iou_others'])  # in neither prediction nor gt
    assert out['miou'] == pytest.approx((1 / 3 + 0) / 2)
    # Occupied vs free: TP 2, FP 1 (free called car), FN 0.
    assert out['iou_geo'] == pytest.approx(2 / 3)
    assert out['acc'] == pytest.approx(2 / 4)
    assert out['num_voxels'] == 4


def test_confusion_and_iou_helpers():
    hist = confusion(
        np.array([0, 1, 1, 2]), np.array([0, 1, 2, 2]),
        np.array([True, True, True, False]), 3)
    np.testing.assert_array_equal(hist, [[1, 0, 0], [0, 1, 0], [0, 1, 0]])
    np.testing.assert_allclose(iou_from_confusion(hist), [1., 0.5, 0.])
    # Labels from num_classes up are no class (Occ3D skips ids >= 18).
    np.testing.assert_array_equal(
        confusion(
            np.array([0, 1]), np.array([3, 1]), np.array([True, True]), 3),
        [[0, 0, 0], [0, 1, 0], [0, 0, 0]])


def test_table_counts_ground_truth_and_the_constant_is_its_majority(
        monkeypatch):
    """The table's voxel column and the constant predictor follow the
    ground truth (3 occupied, 1 free), not the prediction (all free)."""
    import projects.paver.evaluation.paver_occ_metric as module
    logged = record_log(monkeypatch, module)
    out = _evaluate(
        PaverOccMetric(target='evidence'),
        [_sample([0, 0, 0, 0], [0, 1, 1, 1], [True] * 4)])
    assert (out['iou_occupied_const'], out['iou_free_const']) == (0.75, 0.0)
    assert (out['iou_free'], out['iou_occupied']) == (0.25, 0.0)
    table, = logged
    cells = [[c.strip() for c in line.split('|')[1:-1]]
             for line in table.splitlines() if line.startswith('|')]
    assert cells[1:3] == [['free', '1', '0.2500', '0.0000'],
                          ['occupied', '3', '0.0000', '0.7500']]
    assert table.endswith('constant predictor: always occupied')


def test_no_voxels_and_bad_inputs():
    out = _evaluate(PaverOccMetric(), [_sample([0], [0], [False])])
    assert out['num_voxels'] == 0
    assert math.isnan(out['miou']) and math.isnan(out['acc'])
    with pytest.raises(ValueError, match="target 'x'"):
        PaverOccMetric(target='x')
    with pytest.raises(KeyError, match="no 'pred_occ'"):
        PaverOccMetric().process({}, [dict()])
    bad = _sample([0, 1], [0, 1], [True, True])
    bad['pred_occ']['gt_mask'] = torch.ones(1, 1, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match='shapes differ'):
        PaverOccMetric().process({}, [bad])
