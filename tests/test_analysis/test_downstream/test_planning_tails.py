"""Planning error tails on results files written here in VAD's format.

The format is hustvl/VAD's (commit 1688c4b): ``tools/test.py`` dumps with
``mmcv.dump`` (pickle, protocol 2) the list its test loop returns, one dict
per sample with ``pts_bbox`` and ``metric_results``
(``projects/mmdet3d_plugin/VAD/VAD.py``: ``simple_test`` puts the dict that
``simple_test_pts`` builds from ``compute_motion_metric_vip3d`` (``gt_car``,
``ADE_car``, ...) updated with ``compute_planner_metric_stp3``
(``plan_L2_{1,2,3}s``, ``plan_obj_col_*``, ``plan_obj_box_col_*``,
``fut_valid_flag``); invalid samples carry 0.0). With a launcher the dumped
object is ``{'bbox_results': list}`` (``VAD/apis/test.py``
``custom_multi_gpu_test``). VAD's printed average is
``VADCustomNuScenesDataset.evaluate``
(``projects/mmdet3d_plugin/datasets/nuscenes_vad_dataset.py``): each key's
sum over samples with ``fut_valid_flag``, divided by their number. The
val infos are ``tools/data_converter/vad_nuscenes_converter.py``'s
``dict(infos=[...], metadata=...)``, read in timestamp order (mmdet3d 0.x
``NuScenesDataset.load_annotations``).
"""
import json
import os.path as osp
import pickle
import warnings

import numpy as np
import pytest

from projects.paver.analysis.downstream import planning_tails as tails
from projects.paver.analysis.downstream.planning_tails import (
    PlanningTailsError, read_planning_run, weighted_worst_mean)
from projects.paver.evaluation.stats import (scene_bootstrap,
                                             scene_bootstrap_statistic)
from tests.conftest import run_tool
from tests.test_analysis.test_downstream.test_results_io import dump_under

MOTION_KEYS = tuple(f'{m}_{c}' for m in ('gt', 'cnt_ade', 'cnt_fde', 'hit',
                                         'fp', 'ADE', 'FDE', 'MR')
                    for c in ('car', 'pedestrian'))

#: Per-sample average L2 (m) of the 20 valid samples; each sample's
#: horizons are (a/2, a, 3a/2), whose mean is a.
AVERAGES = (0.2, 0.4, 5.0, 0.6, 0.8, 1.0, 0.2, 2.0, 0.4, 0.6, 3.0, 0.8, 1.0,
            2.5, 0.2, 4.0, 0.4, 0.6, 0.8, 1.5)
#: Index (in the file) of the one sample without a valid future.
INVALID = 7


class _Boxes:
    """Pickled under mmdet3d 0.x's module path, absent here."""

    def __init__(self, n):
        self.tensor = np.zeros((n, 9), dtype=np.float32)


def _metric_results(avg, valid, box_col=0.0, gt_car=3.0):
    metrics = {k: 0.0 for k in MOTION_KEYS}
    metrics['gt_car'] = gt_car
    metrics['fut_valid_flag'] = valid
    for sec, scale in ((1, 0.5), (2, 1.0), (3, 1.5)):
        metrics[f'plan_L2_{sec}s'] = avg * scale if valid else 0.0
        metrics[f'plan_obj_col_{sec}s'] = 0.0
        metrics[f'plan_obj_box_col_{sec}s'] = box_col if valid else 0.0
    return metrics


def _samples(averages=AVERAGES, box_cols=None, gt_cars=None):
    box_cols = box_cols or [0.0] * len(averages)
    gt_cars = gt_cars or [3.0] * len(averages)
    out = []
    for a, c, g in zip(averages, box_cols, gt_cars):
        out.append(_metric_results(a, True, c, g))
    out.insert(INVALID, _metric_results(0.0, False))
    return out


def _dump(path, metrics_list, wrap=False):
    """Write ``metrics_list`` as VAD's tools/test.py --out does (the boxes
    under mmdet3d 0.x's module path: :func:`.test_results_io.dump_under`).
    """
    results = [
        dict(
            pts_bbox=dict(boxes_3d=_Boxes(2), scores_3d=np.ones(2)),
            metric_results=m) for m in metrics_list
    ]
    return dump_under(
        path, dict(bbox_results=results) if wrap else results, cls=_Boxes)


def _infos(path, n, scenes, valid, order=None):
    """Val infos as vad_nuscenes_converter.py writes them, stored out of
    timestamp order (``order`` permutes them in the file)."""
    infos = [
        dict(
            token=f'tok{i}',
            scene_token=scenes[i],
            timestamp=1000 + i,
            fut_valid_flag=valid[i]) for i in range(n)
    ]
    order = order if order is not None else list(range(n))[::-1]
    with open(path, 'wb') as f:
        pickle.dump(
            dict(
                infos=[infos[i] for i in order],
                metadata=dict(version='v1.0-trainval')),
            f,
            protocol=2)
    return str(path)


def test_vad_average_and_tails_exact(tmp_path):
    # Box collision 0.5 on the sample of average 3.0 and on one of 0.2.
    cols = [0.0] * 20
    cols[10], cols[0] = 0.5, 0.5
    samples = _samples(box_cols=cols)
    samples[3]['plan_obj_col_2s'] = 0.25  # one occupancy collision
    run = read_planning_run(_dump(tmp_path / 'r.pkl', samples))
    assert run.valid.sum() == 20 and run.valid.size == 21
    assert not run.valid[INVALID]
    # Each array is its own metric, horizons in order.
    np.testing.assert_allclose(run.l2[0], [0.1, 0.2, 0.3], rtol=1e-15)
    np.testing.assert_array_equal(run.obj_col[3], [0.0, 0.25, 0.0])
    assert run.obj_col.sum() == 0.25
    np.testing.assert_array_equal(run.box_col[0], [0.5, 0.5, 0.5])
    avg = tails.vad_average(run)
    # 0.5 / 1 / 1.5 times the sum 26.0 of the averages, over 20 samples.
    assert avg['plan_L2_1s'] == pytest.approx(0.65, abs=1e-12)
    assert avg['plan_L2_2s'] == pytest.approx(1.3, abs=1e-12)
    assert avg['plan_L2_3s'] == pytest.approx(1.95, abs=1e-12)
    assert avg['avg'] == pytest.approx(1.3, abs=1e-12)
    rows = {
        r['tail']: r
        for r in tails.tail_table(run, (25.0, 10.0, 5.0, 1.0))
    }
    assert rows['all']['count'] == 20
    assert rows['all']['l2'] == pytest.approx(avg['avg'], abs=1e-12)
    # ceil(5) = 5: 5.0, 4.0, 3.0, 2.5, 2.0; ceil(2) = 2; ceil(1) = 1;
    # ceil(0.2) = 1.
    assert rows['worst 25 %']['count'] == 5
    assert rows['worst 25 %']['l2'] == pytest.approx(16.5 / 5, abs=1e-12)
    assert rows['worst 10 %']['count'] == 2
    assert rows['worst 10 %']['l2'] == pytest.approx(4.5, abs=1e-12)
    assert rows['worst 5 %']['l2'] == pytest.approx(5.0, abs=1e-12)
    assert rows['worst 1 %']['count'] == 1
    # Collision on the worst sets: the 3.0 sample is in the worst 25 %
    # (mean over horizons 0.5, one of five samples); the 0.2 one nowhere.
    assert rows['worst 25 %']['box_col'] == pytest.approx(0.1, abs=1e-12)
    assert rows['worst 10 %']['box_col'] == 0.0
    assert rows['all']['box_col'] == pytest.approx(0.05, abs=1e-12)
    # The curve: 60 log-spaced shares from one sample's (5 %) to all.
    q, means = tails.tail_curve(run)
    assert q.shape == means.shape == (60, )
    assert (q[0], q[-1]) == pytest.approx((5.0, 100.0))
    assert (means[0], means[-1]) == pytest.approx((5.0, avg['avg']))


def test_worst_count_rounds_up_exactly():
    assert tails.worst_count(10, 30) == 3  # 0.1 * 30 is 3.0000000000000004
    assert tails.worst_count(10, 6019) == 602
    assert tails.worst_count(5, 6019) == 301
    assert tails.worst_count(1, 6019) == 61
    assert tails.worst_count(1, 20) == 1
    assert tails.worst_count(100, 20) == 20
    assert tails.worst_count(10, 0) == 0
    assert tails.worst_count(50, 1) == 1
    assert tails.worst_count(0, 20) == 1  # at least one sample


def test_ties_keep_dataset_order(tmp_path):
    # All averages equal: the worst 15 % (3 of 20) are the first three
    # valid samples, so the collision of the third one counts.
    cols = [0.0] * 20
    cols[2] = 1.0
    run = read_planning_run(
        _dump(tmp_path / 'r.pkl', _samples([1.0] * 20, box_cols=cols)))
    row = tails.tail_table(run, (15.0, ))[1]
    assert row['count'] == 3 and row['box_col'] == pytest.approx(1 / 3)


def test_launcher_format_and_stp3_keys(tmp_path):
    path = _dump(tmp_path / 'r.pkl', _samples(), wrap=True)
    assert read_planning_run(path).valid.sum() == 20
    with pytest.raises(PlanningTailsError, match="'plan_L2_stp3_1s'"):
        read_planning_run(path, convention='stp3')


def test_weighted_worst_mean_is_the_expanded_multiset():
    rng = np.random.default_rng(3)
    values = rng.normal(size=40).round(1)  # ties included
    weights = rng.integers(0, 4, size=40).astype(np.float64)
    expanded = np.sort(np.repeat(values, weights.astype(int)))[::-1]
    for percent in (1.0, 5.0, 10.0, 37.5, 100.0):
        k = tails.worst_count(percent, expanded.size)
        assert weighted_worst_mean(values, weights, percent) == \
            pytest.approx(expanded[:k].mean(), abs=1e-12)


def test_worst_mean_of_no_occurrences_is_nan_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert np.isnan(weighted_worst_mean([1.0, 2.0], [0.0, 0.0], 10.0))


def test_bootstrap_of_a_constant_shift_is_exact():
    # Every sample of the run errs 0.5 m less than the baseline: the
    # ranking is the same, so every tail of every resample differs by -0.5.
    rng = np.random.default_rng(0)
    base = rng.uniform(0.1, 4.0, size=30)
    scenes = np.repeat(['s0', 's1', 's2', 's3', 's4'], 6)
    for percent in (100.0, 10.0, 1.0):
        out = scene_bootstrap_statistic(
            base - 0.5,
            scenes,
            lambda v, w, p=percent: weighted_worst_mean(v, w, p),
            reference=base,
            num_samples=200)
        assert out['delta'] == pytest.approx(-0.5, abs=1e-12)
        assert out['delta_low'] == pytest.approx(-0.5, abs=1e-12)
        assert out['delta_high'] == pytest.approx(-0.5, abs=1e-12)


def test_bootstrap_of_the_mean_is_scene_bootstraps():
    # 100 % tail = the entry-weighted mean: the same draws as
    # scene_bootstrap (scenes in sorted order) give the same intervals.
    rng = np.random.default_rng(1)
    scenes = np.array(['b', 'a', 'c', 'a', 'b', 'b', 'c', 'd'])
    run, ref = rng.uniform(size=8), rng.uniform(size=8)
    out = scene_bootstrap_statistic(
        run,
        scenes,
        lambda v, w: weighted_worst_mean(v, w, 100.0),
        reference=ref,
        num_samples=300,
        seed=4)
    names = sorted(set(scenes))
    sums = [run[scenes == s].sum() for s in names]
    ref_sums = [ref[scenes == s].sum() for s in names]
    counts = [(scenes == s).sum() for s in names]
    expected = scene_bootstrap(
        np.array(sums),
        np.array(counts),
        num_samples=300,
        seed=4,
        reference=np.array(ref_sums))
    for key in ('mean', 'low', 'high', 'delta', 'delta_low', 'delta_high'):
        assert out[key] == pytest.approx(expected[key], abs=1e-12), key


def test_paired_comparison_against_a_baseline(tmp_path):
    better = [a / 2 for a in AVERAGES]
    run = read_planning_run(_dump(tmp_path / 'p.pkl', _samples(better)))
    base = read_planning_run(_dump(tmp_path / 's.pkl', _samples()))
    scenes = np.array([f's{i // 7}' for i in range(21)])
    rows = tails.compare_runs(run, base, scenes, (10.0, ), num_samples=100)
    assert [r['tail'] for r in rows] == ['all', 'worst 10 %']
    assert rows[0]['baseline'] == pytest.approx(1.3, abs=1e-12)
    assert rows[0]['delta'] == pytest.approx(-0.65, abs=1e-12)
    assert rows[1]['run'] == pytest.approx(2.25, abs=1e-12)
    assert rows[1]['delta'] == pytest.approx(-2.25, abs=1e-12)
    assert rows[1]['delta_low'] <= rows[1]['delta'] <= rows[1]['delta_high']


def test_sample_index_in_timestamp_order(tmp_path):
    scenes = [f's{i // 7}' for i in range(21)]
    valid = [i != INVALID for i in range(21)]
    index = tails.read_sample_index(
        _infos(tmp_path / 'i.pkl', 21, scenes, valid))
    assert index.tokens == [f'tok{i}' for i in range(21)]
    assert list(index.scenes) == scenes
    assert list(index.fut_valid) == valid
    every_other = tails.read_sample_index(
        str(tmp_path / 'i.pkl'), load_interval=2)
    assert every_other.tokens == [f'tok{i}' for i in range(0, 21, 2)]


def test_tool_end_to_end(tmp_path, monkeypatch):
    """The tool's table and files; the scratch run's box collision 0.5 on
    two samples (5 % over all 20)."""
    import projects.paver.visualization.downstream_figures as figures
    cols = [0.0] * 20
    cols[10], cols[0] = 0.5, 0.5
    run = _dump(tmp_path / 'paver.pkl', _samples([a / 2 for a in AVERAGES]))
    base = _dump(tmp_path / 'scratch.pkl', _samples(box_cols=cols))
    scenes = [f's{i // 7}' for i in range(21)]
    info = _infos(tmp_path / 'val.pkl', 21, scenes,
                  [i != INVALID for i in range(21)])
    out = tmp_path / 'out'
    drawn = []
    draw = figures.save_tail_curves
    monkeypatch.setattr(
        figures, 'save_tail_curves', lambda curves, marks, path: drawn.append(
            (curves, marks)) or draw(curves, marks, path))
    proc = run_tool('analysis/planning_tails', run, '--baseline', base,
                    '--info', info, '--out', str(out), '--num-bootstrap', '50')
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout
    assert 'paver - scratch' in printed and '1.3000' in printed
    report = json.loads((out / 'planning_tails.json').read_text())
    assert [r['name'] for r in report['runs']] == ['paver', 'scratch']
    assert report['runs'][1]['tails'][1]['l2'] == pytest.approx(4.5)
    assert report['comparisons'][0]['rows'][0]['delta'] == \
        pytest.approx(-0.65)
    assert osp.getsize(out / 'planning_tails.png') > 1000
    # Each run's row: L2 / box collision in percent of every tail.
    line, = [ln for ln in printed.splitlines() if ln.startswith('scratch ')]
    assert line.endswith(''.join(f" {t['l2']:6.3f}/{100 * t['box_col']:5.2f}%"
                                 for t in report['runs'][1]['tails']))
    assert ' 1.300/ 5.00%' in line
    # The method's tails (10, 5, 1 %) of the 20 valid samples, counted on
    # the first run; then each of the paired comparison's rows.
    lines = printed.splitlines()
    assert 'samples per set (paver): all: 20, worst 10 %: 2, worst 5 %: 1, ' \
        'worst 1 %: 1' in lines
    rows = report['comparisons'][0]['rows']
    assert [r['tail']
            for r in rows] == ['all', 'worst 10 %', 'worst 5 %', 'worst 1 %']
    printed_rows = [ln for ln in lines if ln.startswith('  ')]
    assert printed_rows == [
        f"  {r['tail']:<13} {r['run']:7.3f} vs {r['baseline']:7.3f}: "
        f"{r['delta']:+7.3f} [{r['delta_low']:+7.3f}, {r['delta_high']:+7.3f}]"
        for r in rows
    ]
    assert printed_rows[0].startswith('  all             0.650 vs   1.300:  '
                                      '-0.650 [')
    # The figure marks every run's tails at their percentages.
    (curves, marks), = drawn
    assert list(curves) == list(marks) == ['paver', 'scratch']
    assert marks['scratch'] == {
        t['percent']: t['l2']
        for t in report['runs'][1]['tails']
    }
    assert len(marks['paver']) == len(report['runs'][0]['tails']) > 1


def test_error_runs_of_different_lengths(tmp_path):
    a = read_planning_run(_dump(tmp_path / 'a.pkl', _samples()))
    b = read_planning_run(_dump(tmp_path / 'b.pkl', _samples()[:-1]))
    with pytest.raises(PlanningTailsError, match='b.pkl have different len'):
        tails.check_same_samples([a, b])


def test_runs_compare_gt_counts_only_when_both_have_them(tmp_path):
    samples = _samples()
    a = read_planning_run(_dump(tmp_path / 'a.pkl', samples))
    del samples[4]['gt_car']
    b = read_planning_run(_dump(tmp_path / 'b.pkl', samples))
    assert a.gt_counts is not None and b.gt_counts is None
    tails.check_same_samples([a, b])
    tails.check_same_samples([b, a])


def test_error_runs_in_different_orders(tmp_path):
    # Same L2s, but the ground-truth car count of one sample differs.
    gt = [3.0] * 20
    gt[4] = gt[9] = 5.0
    a = read_planning_run(_dump(tmp_path / 'a.pkl', _samples()))
    b = read_planning_run(_dump(tmp_path / 'b.pkl', _samples(gt_cars=gt)))
    with pytest.raises(
            PlanningTailsError,
            match='ground-truth agent counts at 2 samples, first '
            'index 4: the runs are in different orders'):
        tails.check_same_samples([a, b])
    shifted = _samples()
    shifted.insert(0, shifted.pop(INVALID))  # the invalid sample moved
    c = read_planning_run(_dump(tmp_path / 'c.pkl', shifted))
    with pytest.raises(PlanningTailsError, match='c.pkl differ in fut_valid'):
        tails.check_same_samples([a, c])


def test_error_file_without_metric_results(tmp_path):
    path = tmp_path / 'det.pkl'
    with open(path, 'wb') as f:
        pickle.dump([dict(pts_bbox={})], f)
    with pytest.raises(
            PlanningTailsError,
            match=r"det.pkl: sample 0 has no 'metric_results'"):
        read_planning_run(str(path))
    with open(path, 'wb') as f:
        pickle.dump({'pts_bbox': 1}, f)
    with pytest.raises(PlanningTailsError, match='det.pkl: expected the'):
        read_planning_run(str(path))
    with pytest.raises(FileNotFoundError, match='nope.pkl'):
        read_planning_run(str(tmp_path / 'nope.pkl'))


def test_error_non_finite_l2(tmp_path):
    samples = _samples()
    samples[3]['plan_L2_2s'] = float('nan')
    with pytest.raises(
            PlanningTailsError, match=r"r.pkl: sample 3 .*'plan_L2_2s'.* nan"):
        read_planning_run(_dump(tmp_path / 'r.pkl', samples))


def test_error_metric_not_a_number(tmp_path):
    samples = _samples()
    samples[2]['plan_L2_1s'] = None  # float(None): TypeError
    samples[5]['plan_obj_col_3s'] = 'n/a'  # float('n/a'): ValueError
    with pytest.raises(
            PlanningTailsError,
            match=r"r.pkl: sample 2 metric_results\['plan_L2_1s'\] is not "
            r'a number \(NoneType\)'):
        read_planning_run(_dump(tmp_path / 'r.pkl', samples))
    samples[2]['plan_L2_1s'] = 0.1
    with pytest.raises(
            PlanningTailsError,
            match=r"sample 5 metric_results\['plan_obj_col_3s'\] is not a "
            r'number \(str\)'):
        read_planning_run(_dump(tmp_path / 'r.pkl', samples))


def test_error_info_of_another_split(tmp_path):
    run = _dump(tmp_path / 'r.pkl', _samples())
    base = _dump(tmp_path / 'b.pkl', _samples())
    scenes = [f's{i // 7}' for i in range(30)]
    valid = [True] * 30
    short = _infos(tmp_path / 'train.pkl', 30, scenes, valid)
    with pytest.raises(
            PlanningTailsError,
            match='train.pkl holds 30 samples but .*r.pkl holds '
            '21: the info file is of another split'):
        tails.analyse_runs([run], baseline=base, info=short, num_samples=10)
    # The run's sample 7 is invalid; the info's 7 and 12 disagree with it.
    valid[12] = False
    flags = _infos(tmp_path / 'other.pkl', 21, scenes, valid)
    with pytest.raises(
            PlanningTailsError,
            match=r'other.pkl and .*r.pkl disagree on '
            r'fut_valid_flag at 2 indices, first 7 \(token tok7\)'):
        tails.analyse_runs([run], baseline=base, info=flags, num_samples=10)
    with pytest.raises(PlanningTailsError, match='needs the val info file'):
        tails.analyse_runs([run], baseline=base)


def test_error_info_without_a_field(tmp_path):
    path = tmp_path / 'val.pkl'
    infos = [dict(token='t0', scene_token='s0', timestamp=1), 'not a dict']
    with open(path, 'wb') as f:
        pickle.dump(dict(infos=infos), f, protocol=2)
    with pytest.raises(
            PlanningTailsError,
            match=r"val.pkl: info 1 has no 'timestamp' \(expected the val "
            'infos'):
        tails.read_sample_index(str(path))
    with open(path, 'wb') as f:
        pickle.dump(dict(infos=infos[:1] + [dict(timestamp=2)]), f)
    with pytest.raises(PlanningTailsError, match="info 1 has no 'token'"):
        tails.read_sample_index(str(path))


def test_error_info_file_of_another_kind(tmp_path):
    path = tmp_path / 'list.pkl'
    with open(path, 'wb') as f:
        pickle.dump([1, 2, 3], f, protocol=2)
    with pytest.raises(
            tails.PlanningTailsError,
            match=r'list.pkl: not a val info file .* got list'):
        tails.read_sample_index(str(path))


def test_bench2drive_frames_give_folder_frame_tokens(tmp_path):
    """Bench2DriveZoo's infos: a list of frames in file order, the token
    ``<folder>_<frame_idx>``, the scene the clip folder."""
    path = tmp_path / 'b2d_infos_val.pkl'
    frames = [
        dict(folder='clipA', frame_idx=0),
        dict(folder='clipA', frame_idx=5),
        dict(folder='clipB', frame_idx=5)
    ]
    with open(path, 'wb') as f:
        pickle.dump(frames, f, protocol=2)
    index = tails.read_sample_index(str(path))
    assert index.tokens == ['clipA_0', 'clipA_5', 'clipB_5']
    assert list(index.scenes) == ['clipA', 'clipA', 'clipB']
    with open(path, 'wb') as f:
        pickle.dump(frames[:1], f, protocol=2)
    assert tails.read_sample_index(str(path)).tokens == ['clipA_0']
    # Read as Bench2Drive's by its first frame: a later frame without a
    # folder is named, not taken for another kind of file.
    with open(path, 'wb') as f:
        pickle.dump(frames[:2] + [dict(frame_idx=9), 'frame'], f, protocol=2)
    with pytest.raises(
            tails.PlanningTailsError,
            match=r"b2d_infos_val.pkl: info 2 has no 'folder'"):
        tails.read_sample_index(str(path))
    with open(path, 'wb') as f:
        pickle.dump(frames[:2] + ['frame'], f, protocol=2)
    with pytest.raises(
            tails.PlanningTailsError,
            match=r"b2d_infos_val.pkl: info 2 has no 'folder'"):
        tails.read_sample_index(str(path))


def test_gt_counts_need_every_sample(tmp_path):
    """A run keeps per-sample GT counts only when every sample has them."""
    samples = _samples()
    run = read_planning_run(_dump(tmp_path / 'all.pkl', samples))
    assert run.gt_counts.shape == (21, 2)
    # Printed runs stay short: the counts are left out of the repr.
    assert 'gt_counts=' not in repr(run) and 'box_col=' in repr(run)
    del samples[4]['gt_pedestrian']
    assert read_planning_run(_dump(tmp_path / 'some.pkl',
                                   samples)).gt_counts is None


def test_one_run_table_and_files_written_twice(tmp_path):
    """A report of one run (no baseline) formats its tails, and writing it
    twice into one folder replaces the first files."""
    report = tails.analyse_runs([_dump(tmp_path / 'r.pkl', _samples())],
                                num_samples=10)
    # Columns: the run name padded to at least 8, valid count, VAD avg.
    head, row = tails.format_tails(report).splitlines()[1:3]
    assert head.startswith('run' + ' ' * 7 + 'valid')
    assert row.startswith('r' + ' ' * 8 + '    20   1.3000')
    first = tails.write_tails(report, str(tmp_path / 'out'))
    assert tails.write_tails(report, str(tmp_path / 'out')) == first


def test_analyse_runs_defaults(tmp_path):
    """Without a baseline no info file is needed; 1000 resamples and seed 0
    by default (the report records both)."""
    report = tails.analyse_runs([_dump(tmp_path / 'r.pkl', _samples())])
    assert (report['num_bootstrap'], report['seed']) == (1000, 0)
    assert report['comparisons'] == []


def test_compare_runs_defaults_to_1000_resamples(tmp_path):
    a = read_planning_run(_dump(tmp_path / 'a.pkl', _samples()))
    b = read_planning_run(
        _dump(tmp_path / 'b.pkl', _samples([x / 2 for x in AVERAGES])))
    scenes = np.array([f's{i}' for i in range(21)])  # one sample each
    assert tails.compare_runs(a, b, scenes) == tails.compare_runs(
        a, b, scenes, num_samples=1000)
    assert tails.compare_runs(a, b, scenes) != tails.compare_runs(
        a, b, scenes, num_samples=999)
    # Seed 0 by default.
    assert tails.compare_runs(a, b, scenes) == tails.compare_runs(
        a, b, scenes, seed=0)
    assert tails.compare_runs(a, b, scenes) != tails.compare_runs(
        a, b, scenes, seed=1)
