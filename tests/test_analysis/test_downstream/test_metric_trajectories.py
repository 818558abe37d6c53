"""Evaluator trajectories and their metric structure.

The results files are written here in hustvl/VAD's format (commit 1688c4b):
``tools/test.py --out`` dumps (``mmcv.dump``, pickle protocol 2) one dict
per sample whose ``metric_results`` is ``VAD.simple_test_pts``'s dict: the
motion counts of ``compute_motion_metric_vip3d`` (``gt_car``, ``hit_car``,
``ADE_car`` ... ; ``ADE`` / ``FDE`` sums are 0-d tensors) updated with
``compute_planner_metric_stp3``'s ``plan_*`` keys and ``fut_valid_flag``
(0.0 on invalid samples). The expected values follow
``VADCustomNuScenesDataset.evaluate`` by hand: motion from sums over all
samples (``EPA = (hit - 0.5 fp) / gt``, ``ADE = ADE / cnt_ade``, ``FDE =
FDE / cnt_fde``, ``MR = MR / cnt_fde``), planning each key's sum over the
valid samples over their number. The printed log is what its
``evaluate`` and ``tools/test.py`` print (``print(f'{k}: {v}')`` of the
motion dict, ``print("{}:{}".format(k, v))`` of the planning dict, then
``print(dataset.evaluate(...))``).
"""
import json
import os.path as osp
import pickle

import numpy as np
import pytest
import torch

from projects.paver.analysis.downstream.evaluator_metrics import (
    CheckpointMetrics, EvaluatorMetricsError, epoch_from_name,
    read_checkpoint_files, read_log_metrics, read_metric_csv,
    read_results_metrics, write_metric_csv)
from projects.paver.analysis.downstream.trajectories import (
    MetricTable, format_structure, metric_structure, orientation,
    write_trajectories)
from tests.conftest import load_tool

#: Per-sample motion counts of 4 samples (the second has no valid future,
#: and VAD still sums its motion counts).
MOTION = dict(
    gt_car=(2, 2, 1, 1),
    cnt_ade_car=(1, 2, 1, 1),
    cnt_fde_car=(1, 1, 1, 1),
    hit_car=(1, 2, 0, 1),
    fp_car=(1, 0, 1, 0),
    ADE_car=(1.0, 2.0, 0.5, 0.5),
    FDE_car=(2.0, 1.0, 0.5, 0.5),
    MR_car=(1, 0, 1, 0),
    gt_pedestrian=(1, 0, 1, 2),
    cnt_ade_pedestrian=(1, 0, 1, 2),
    cnt_fde_pedestrian=(1, 0, 0, 2),
    hit_pedestrian=(1, 0, 0, 2),
    fp_pedestrian=(0, 0, 0, 2),
    ADE_pedestrian=(0.25, 0.0, 0.75, 1.0),
    FDE_pedestrian=(0.5, 0.0, 0.0, 1.5),
    MR_pedestrian=(0, 0, 0, 1),
)
VALID = (True, False, True, True)
L2 = ((0.2, 0.4, 0.9), (0, 0, 0), (0.4, 0.8, 1.2), (0.9, 1.5, 2.1))
BOX_COL = ((0.0, 0.0, 0.5), (0, 0, 0), (0.0, 0.25, 1 / 3), (0.0, 0.0, 0.0))


def _results(scale=1.0):
    samples = []
    for i in range(4):
        m = {}
        for key, values in MOTION.items():
            # VAD's ADE / FDE sums are tensors, its counts floats.
            v = values[i]
            m[key] = torch.tensor(float(v)) if key[:3] in ('ADE',
                                                           'FDE') else float(v)
        for h in range(3):
            m[f'plan_L2_{h + 1}s'] = scale * L2[i][h] if VALID[i] else 0.0
            m[f'plan_obj_col_{h + 1}s'] = 0.0
            m[f'plan_obj_box_col_{h + 1}s'] = BOX_COL[i][h]
        m['fut_valid_flag'] = VALID[i]
        samples.append(
            dict(pts_bbox=dict(scores_3d=torch.ones(2)), metric_results=m))
    return samples


def _dump(path, obj):
    with open(path, 'wb') as f:
        pickle.dump(obj, f, protocol=2)
    return str(path)


def _expected():
    """VAD's printed values, by hand from MOTION / L2 / BOX_COL."""
    s = {k: sum(v) for k, v in MOTION.items()}
    out = {}
    for c in ('car', 'pedestrian'):
        out[f'EPA_{c}'] = (s[f'hit_{c}'] - 0.5 * s[f'fp_{c}']) / s[f'gt_{c}']
        out[f'ADE_{c}'] = s[f'ADE_{c}'] / s[f'cnt_ade_{c}']
        out[f'FDE_{c}'] = s[f'FDE_{c}'] / s[f'cnt_fde_{c}']
        out[f'MR_{c}'] = s[f'MR_{c}'] / s[f'cnt_fde_{c}']
    valid = [i for i in range(4) if VALID[i]]
    for h in range(3):
        out[f'plan_L2_{h + 1}s'] = sum(L2[i][h] for i in valid) / 3
        out[f'plan_obj_box_col_{h + 1}s'] = sum(BOX_COL[i][h]
                                                for i in valid) / 3
    return out


def test_vad_results_give_vads_printed_averages(tmp_path):
    got = read_results_metrics(_dump(tmp_path / 'r.pkl', _results()))
    want = _expected()
    # The numbers themselves: car EPA (4 - 0.5 * 2) / 6, car ADE 4 / 5,
    # pedestrian MR 1 / 3, L2 at 1 s (0.2 + 0.4 + 0.9) / 3.
    assert want['EPA_car'] == 0.5 and want['ADE_car'] == 0.8
    assert want['MR_pedestrian'] == pytest.approx(1 / 3)
    assert want['plan_L2_1s'] == pytest.approx(0.5)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    assert got['plan_obj_col_2s'] == 0.0
    # The papers' "Avg": the mean of the three horizons.
    assert got['plan_L2_avg'] == pytest.approx(
        np.mean([want[f'plan_L2_{h}s'] for h in (1, 2, 3)]), abs=1e-12)
    assert got['plan_obj_box_col_avg'] == pytest.approx(
        (0.5 + 0.25 + 1 / 3) / 9, abs=1e-12)
    assert 'fut_valid_flag' not in got and 'gt_car' not in got


def test_launcher_wrapping_and_genad_stp3_keys(tmp_path):
    samples = _results()
    # GenAD: the _stp3 keys exist on valid samples only.
    for s, valid in zip(samples, VALID):
        if valid:
            s['metric_results']['plan_L2_stp3_1s'] = 1.0
    got = read_results_metrics(
        _dump(tmp_path / 'r.pkl', dict(bbox_results=samples)))
    assert got['plan_L2_stp3_1s'] == 1.0
    assert got['plan_L2_1s'] == pytest.approx(0.5)


def test_results_errors_name_the_file(tmp_path):
    samples = _results()
    del samples[2]['metric_results']['plan_L2_2s']
    path = _dump(tmp_path / 'gap.pkl', samples)
    with pytest.raises(
            EvaluatorMetricsError,
            match=r"gap.pkl: valid sample 2 has no .*plan_L2_2s"):
        read_results_metrics(path)
    none_valid = _results()
    for s in none_valid:
        s['metric_results']['fut_valid_flag'] = False
    with pytest.raises(EvaluatorMetricsError, match='no sample has fut_valid'):
        read_results_metrics(_dump(tmp_path / 'nv.pkl', none_valid))
    text = tmp_path / 'results_epoch_3.pkl'
    text.write_text('not a pickle')
    with pytest.raises(
            pickle.UnpicklingError,
            match='results_epoch_3.pkl: not a readable pickle'):
        read_checkpoint_files('a', [str(text)])
    with pytest.raises(FileNotFoundError, match='results_epoch_4.pkl'):
        read_checkpoint_files('a', [str(tmp_path / 'results_epoch_4.pkl')])


LOG = """\
writing results to work_dirs/results_epoch_6.pkl


-------------- Motion Prediction --------------
EPA_car: tensor(0.5123)
EPA_pedestrian: 0.25
ADE_car: tensor(0.8000, device='cuda:0')
ADE_pedestrian: tensor(0.7000)
FDE_car: tensor(1.1000)
FDE_pedestrian: tensor(0.9000)
MR_car: 0.2
MR_pedestrian: 0.1


-------------- Planning --------------
gt_car:3.5
plan_L2_1s:0.41
plan_L2_2s:0.70
plan_L2_3s:1.05
plan_obj_col_1s:0.0
plan_obj_col_2s:0.001
plan_obj_col_3s:0.002
plan_obj_box_col_1s:0.001
plan_obj_box_col_2s:0.002
plan_obj_box_col_3s:0.006
fut_valid_flag:1.0
Formating bboxes of pts_bbox
[>>>>>>>>>>] 6019/6019, 20.0 task/s, elapsed: 300s, ETA:     0s
{'pts_bbox_NuScenes/car_AP_dist_0.5': 0.3, 'pts_bbox_NuScenes/mATE': 0.7, \
'pts_bbox_NuScenes/NDS': 0.4321, 'pts_bbox_NuScenes/mAP': 0.2765, \
'NuscMap_chamfer/divider_AP': np.float64(0.5), 'NuscMap_chamfer/mAP': \
0.4567, 'NuscMap_chamfer/boundary_AP_thr_1.0': np.float64(nan)}
"""


def test_printed_log(tmp_path):
    path = tmp_path / 'test_epoch_6.log'
    path.write_text(LOG)
    got = read_log_metrics(str(path))
    assert got['EPA_car'] == 0.5123 and got['EPA_pedestrian'] == 0.25
    assert got['ADE_car'] == 0.8 and got['MR_pedestrian'] == 0.1
    assert got['plan_L2_1s'] == 0.41 and got['plan_obj_box_col_3s'] == 0.006
    assert got['plan_L2_avg'] == pytest.approx((0.41 + 0.70 + 1.05) / 3)
    assert got['pts_bbox_NuScenes/NDS'] == 0.4321
    assert got['NuscMap_chamfer/mAP'] == 0.4567
    assert got['NuscMap_chamfer/divider_AP'] == 0.5
    assert np.isnan(got['NuscMap_chamfer/boundary_AP_thr_1.0'])
    # Non-metrics VAD prints in the planning block are not metrics.
    assert 'gt_car' not in got and 'fut_valid_flag' not in got
    other = tmp_path / 'notes.txt'
    other.write_text('nothing here\n')
    with pytest.raises(EvaluatorMetricsError, match='notes.txt: holds none'):
        read_log_metrics(str(other))


def test_files_of_one_epoch_merge_results_first(tmp_path):
    pkl = _dump(tmp_path / 'results_epoch_6.pkl', _results())
    log = tmp_path / 'test_epoch_6.log'
    log.write_text(LOG)
    second = _dump(tmp_path / 'res.pkl', _results(scale=2.0))
    rows = read_checkpoint_files('scratch', [str(log), pkl, f'{second}@8'])
    assert [r.epoch for r in rows] == [6, 8]
    six = rows[0].metrics
    # The results file's exact value wins over the log's 4-decimal print;
    # the log alone has detection.
    assert six['plan_L2_1s'] == pytest.approx(0.5)
    assert six['EPA_car'] == 0.5
    assert six['pts_bbox_NuScenes/NDS'] == 0.4321
    assert rows[0].sources == [str(log), pkl]
    assert rows[1].metrics['plan_L2_1s'] == pytest.approx(1.0)
    assert epoch_from_name('a/ep3/results_iter_1200.pkl') == 1200
    with pytest.raises(EvaluatorMetricsError, match='FILE@EPOCH'):
        epoch_from_name('results.pkl')


def test_csv_round_trip_and_errors(tmp_path):
    rows = [
        CheckpointMetrics('a', 2, {
            'x': 0.1,
            'y': float('nan')
        }),
        CheckpointMetrics('b', 4, {'y': 1 / 3})
    ]
    path = write_metric_csv(rows, str(tmp_path / 't.csv'))
    back = read_metric_csv(path)
    assert [(r.experiment, r.epoch) for r in back] == [('a', 2), ('b', 4)]
    assert back[0].metrics['x'] == 0.1 and np.isnan(back[0].metrics['y'])
    assert back[1].metrics == {'y': 1 / 3}  # repr precision, 'x' absent
    bad = tmp_path / 'bad.csv'
    bad.write_text('experiment,epoch,x\na,1,0.5\na,2,high\n')
    with pytest.raises(
            EvaluatorMetricsError, match=r"bad.csv line 3 column 'x'"):
        read_metric_csv(str(bad))


def test_series_show_gaps_instead_of_bridging_them():
    rows = [CheckpointMetrics('a', e, {'m': float(e)}) for e in (1, 2, 4, 5)]
    rows += [CheckpointMetrics('b', e, {'m': 1.0}) for e in (2, 6, 10)]
    rows.append(CheckpointMetrics('b', 8, {'other': 1.0}))
    table = MetricTable.from_checkpoints(rows)
    series = table.series('m')
    epochs, values = series['a']
    assert epochs.tolist() == [1, 2, 3, 4, 5]
    assert np.isnan(values[2]) and values[[0, 1, 3, 4
                                           ]].tolist() == [1, 2, 4, 5]
    # b evaluates every 2nd epoch; epoch 8 has no 'm'.
    epochs, values = series['b']
    assert epochs.tolist() == [2, 4, 6, 8, 10]
    assert np.isnan(values[[1, 3]]).all() and np.isfinite(values[[0, 2, 4
                                                                  ]]).all()
    assert table.missing() == {
        'm': ['b@8'],
        'other': ['a@1', 'a@2', 'a@4', 'a@5', 'b@2', 'b@6', 'b@10']
    }
    # A metric no row has lacks every row; the ones after it still count.
    assert table.missing(['nope', 'm']) == {
        'nope': table.labels(),
        'm': ['b@8']
    }
    # An experiment of one checkpoint is one point.
    one = MetricTable.from_checkpoints([CheckpointMetrics('c', 7, {'m': 3.0})])
    epochs, values = one.series('m')['c']
    assert epochs.tolist() == [7] and values.tolist() == [3.0]


#: Metrics of the synthetic structure and their orientation.
FACTOR_METRICS = (('pts_bbox_NuScenes/NDS', 1), ('pts_bbox_NuScenes/mAP',
                                                 1), ('plan_L2_avg', -1),
                  ('EPA_car', 1), ('ADE_car', -1), ('NuscMap_chamfer/mAP', 1))
COLLISION = 'plan_obj_box_col_avg'


def _factor_table(seed=0, experiments=4, epochs=10):
    """Metrics driven by two latent factors (the first three mostly by f1,
    the last three mostly by f2), collision by its own independent noise,
    each experiment offset by its own constants."""
    rng = np.random.default_rng(seed)
    weights = np.array([[1.0, 0.2], [0.9, -0.1], [1.1, 0.3], [0.1, 1.0],
                        [-0.2, 1.2], [0.3, 0.9]])
    rows = []
    for e in range(experiments):
        offset = rng.normal(0, 1, size=len(FACTOR_METRICS) + 1)
        f = rng.normal(size=(epochs, 2))
        noise = rng.normal(0, 0.05, size=(epochs, len(FACTOR_METRICS)))
        col = rng.normal(size=epochs)
        for t in range(epochs):
            good = weights @ f[t] + noise[t]  # higher is better
            m = {
                name: sign * good[j] + offset[j]
                for j, (name, sign) in enumerate(FACTOR_METRICS)
            }
            m[COLLISION] = col[t] + offset[-1]
            rows.append(CheckpointMetrics(f'exp{e}', 2 * t, m))
    return MetricTable.from_checkpoints(rows)


def _numpy_reference(table, metrics):
    """Oriented, z-scored, series means removed; eigh of its covariance."""
    signs = np.array([dict(FACTOR_METRICS).get(m, -1) for m in metrics])
    x = table.values[:, [table.metrics.index(m) for m in metrics]] * signs
    z = (x - x.mean(0)) / x.std(0)
    exps = np.array(table.experiments)
    for e in set(table.experiments):
        z[exps == e] -= z[exps == e].mean(0)
    eig, vec = np.linalg.eigh(np.cov(z.T))
    order = np.argsort(eig)[::-1]
    return eig[order], vec[:, order], np.corrcoef(z.T)


def test_structure_of_two_factors_and_independent_collision():
    table = _factor_table()
    metrics = [m for m, _ in FACTOR_METRICS] + [COLLISION]
    s = metric_structure(table, metrics, COLLISION)
    eig, vec, corr = _numpy_reference(table, metrics)
    assert s['eigenvalues'] == pytest.approx(eig.tolist(), rel=1e-9)
    assert s['explained_variance'] == pytest.approx(
        (eig / eig.sum()).tolist(), rel=1e-9, abs=1e-12)
    assert s['cumulative'] == pytest.approx(
        np.cumsum(eig / eig.sum()).tolist(), rel=1e-9)
    assert np.asarray(s['correlation']) == pytest.approx(corr, abs=1e-12)
    # Loadings are numpy's eigenvectors up to sign.
    load = np.asarray(s['loadings'])
    for k in range(3):
        assert abs(load[k] @ vec[:, k]) == pytest.approx(1.0, abs=1e-9)
    # Two factors, then collision on its own third component.
    assert s['cumulative'][1] > 0.8 and s['cumulative'][2] > 0.99
    col = s['collision']
    assert col['component'] == 3 and col['shares'][2] > 0.99
    assert abs(col['loadings'][2]) > 0.99
    assert max(abs(v) for v in col['loadings'][:2]) < 0.1
    assert col['max_abs_correlation'] < 0.3
    # Orientation: NDS (higher) and the L2 (lower) both follow f1.
    i, j = metrics.index('pts_bbox_NuScenes/NDS'), metrics.index('plan_L2_avg')
    assert s['correlation'][i][j] > 0.9
    assert s['orientation']['plan_L2_avg'] == -1
    assert s['rows'] == table.labels() and s['left_out'] == {}
    # Collision's share of each component: eigenvalue x squared loading.
    share = np.asarray(s['eigenvalues']) * load[:, metrics.index(COLLISION)]**2
    assert col['shares'] == pytest.approx(
        (share / share.sum()).tolist(), rel=1e-9, abs=1e-15)
    text = format_structure(s)
    assert ('collision (plan_obj_box_col_avg) loads on PC3: '
            f"{100 * col['shares'][2]:.1f} % of its variance (loading "
            f"{col['loadings'][2]:+.3f}); largest |r| with another metric "
            f"{col['max_abs_correlation']:.3f} ({col['most_correlated']})"
            ) in text.splitlines()
    lines = text.splitlines()
    for i in range(5):
        ev, cum = s['explained_variance'][i], s['cumulative'][i]
        assert f'PC{i + 1:<9} {100 * ev:8.2f} % {100 * cum:9.2f} %' in lines
    # Loadings of the first 5 components (of 7), each metric signed by its
    # orientation: + higher is better, - lower is better.
    header = next(line for line in lines if line.startswith('metric '))
    assert header.split()[1:] == [f'PC{i}' for i in range(1, 6)]
    assert any(line.startswith('+pts_bbox_NuScenes/NDS ') for line in lines)
    assert any(line.startswith('-plan_L2_avg ') for line in lines)
    # Each metric row is as wide as the header: its loadings under PC1-PC5.
    rows = [line for line in lines if line[:1] in '+-' and len(line) > 40]
    assert len(rows) == 7
    assert {len(line) for line in rows} == {len(header)}
    # The name column: the longest name and 2 spaces, then 8 per component.
    width = max(len(m) for m in metrics) + 2
    assert header.index('PC1') == width + 5


def test_structure_lists_what_is_missing():
    table = _factor_table(experiments=2, epochs=4)
    rows = [
        CheckpointMetrics(
            e, n, {
                m: v
                for m, v in zip(table.metrics, table.values[i])
                if not (e == 'exp1' and n == 2 and m == 'EPA_car')
            })
        for i, (e, n) in enumerate(zip(table.experiments, table.epochs))
    ]
    gappy = MetricTable.from_checkpoints(rows)
    s = metric_structure(gappy, collision=COLLISION)
    assert s['left_out'] == {'exp1@2': ['EPA_car']}
    assert s['missing'] == {'EPA_car': ['exp1@2']}
    assert len(s['rows']) == 7
    with pytest.raises(ValueError, match='no known orientation'):
        metric_structure(
            MetricTable.from_checkpoints([
                CheckpointMetrics('a', i, {'speed': float(i)})
                for i in range(3)
            ]),
            collision=None)
    assert orientation('speed', higher_better=['speed']) == 1
    assert orientation('speed', lower_better=['speed']) == -1
    assert orientation('pts_bbox_NuScenes/car_trans_err') == -1
    # Exactly +1 / -1: the figures divide by it and the table prints its sign.
    assert [
        orientation(m)
        for m in ('EPA_car', 'pts_bbox_NuScenes/NDS', 'plan_L2_avg')
    ] == [1, 1, -1]


def test_structure_of_few_checkpoints():
    # Two complete checkpoints are the fewest that have a structure.
    one = MetricTable.from_checkpoints([
        CheckpointMetrics('exp0', 0, {
            'plan_L2_avg': 2.0,
            'EPA_car': 0.5
        }),
        CheckpointMetrics('exp9', 0, {'plan_L2_avg': 1.0})
    ])
    with pytest.raises(ValueError, match='only 1 checkpoints have all of'):
        metric_structure(one, ['plan_L2_avg', 'EPA_car'], collision=None)
    # (plan_L2_avg's standard deviation is exactly 1: not a flat metric.)
    two = MetricTable.from_checkpoints([
        CheckpointMetrics('a', n, {
            'plan_L2_avg': 1.0 + 2 * n,
            'EPA_car': 0.5 - n
        }) for n in range(2)
    ])
    s = metric_structure(two, ['plan_L2_avg', 'EPA_car'], collision=None)
    assert s['rows'] == ['a@0', 'a@1']
    # Both oriented series are the same line: one component explains all.
    # z = [[1, 1], [-1, -1]]: sample covariance (n - 1 = 1) [[2, 2], [2, 2]].
    assert s['explained_variance'] == pytest.approx([1.0, 0.0], abs=1e-12)
    assert s['eigenvalues'] == pytest.approx([4.0, 0.0], abs=1e-12)
    # Fewer checkpoints (3) than metrics (4): 3 components of 4 loadings.
    names = ['plan_L2_avg', 'EPA_car', 'pts_bbox_NuScenes/NDS', 'ADE_car']
    three = MetricTable.from_checkpoints([
        CheckpointMetrics('a', n, {
            m: float((n + 1) * (k + 1) + (n * k) % 3)
            for k, m in enumerate(names)
        }) for n in range(3)
    ])
    s = metric_structure(three, names, collision=None)
    assert np.asarray(s['loadings']).shape == (3, 4)
    assert len(s['eigenvalues']) == 3


def test_tool_writes_table_figures_and_json(tmp_path, capsys):
    table = _factor_table(experiments=2, epochs=5)
    rows = [
        CheckpointMetrics(e, int(n), dict(zip(table.metrics, table.values[i])))
        for i, (e, n) in enumerate(zip(table.experiments, table.epochs))
    ]
    csv_path = write_metric_csv(rows, str(tmp_path / 'in.csv'))
    pkl = _dump(tmp_path / 'results_epoch_3.pkl', _results())
    out = tmp_path / 'out'
    load_tool('analysis/metric_trajectories').main([
        '--csv', csv_path, '--run', 'vad', pkl, f'{pkl}@5', '--out',
        str(out), '--metrics', 'pts_bbox_NuScenes/NDS', 'plan_L2_avg',
        COLLISION
    ])
    printed = capsys.readouterr().out
    # The 'vad' run lacks detection and map: listed, and left out.
    assert 'missing pts_bbox_NuScenes/NDS at 2 checkpoints: vad@3, vad@5' \
        in printed
    assert 'loads on PC' in printed
    assert 'left out (lacking a metric): vad@3 (pts_bbox_NuScenes/NDS' \
        in printed
    for name in ('metric_table.csv', 'metric_trajectories.png',
                 'metric_structure.json', 'metric_structure.png'):
        assert (out / name).stat().st_size > 0, name
    back = read_metric_csv(str(out / 'metric_table.csv'))
    assert len(back) == 12
    with open(out / 'metric_structure.json') as f:
        saved = json.load(f)
    assert len(saved['rows']) == 10 and sorted(
        saved['left_out']) == ['vad@3', 'vad@5']
    assert saved['collision']['metric'] == COLLISION


def test_trajectories_figure_labels_and_files(tmp_path, monkeypatch):
    """With a structure each panel says which way is better (from the
    structure's orientation) and the structure files are written; without
    one (too few complete checkpoints) only the trajectories are drawn."""
    import projects.paver.visualization.downstream_figures as figures
    drawn = []
    draw = figures.save_metric_trajectories
    monkeypatch.setattr(
        figures, 'save_metric_trajectories',
        lambda series, labels, path: drawn.append(
            (list(series), labels)) or draw(series, labels, path))
    table = _factor_table(experiments=2, epochs=3)
    metrics = ['pts_bbox_NuScenes/NDS', 'plan_L2_avg']
    structure = metric_structure(table, metrics, collision=None)
    paths = write_trajectories(table, structure, str(tmp_path / 'with'))
    assert [osp.basename(p) for p in paths] == [
        'metric_trajectories.png', 'metric_structure.json',
        'metric_structure.png'
    ]
    # The structure's metrics, each saying which way is better.
    assert drawn.pop() == (metrics, {
        'pts_bbox_NuScenes/NDS': 'higher is better',
        'plan_L2_avg': 'lower is better'
    })
    out = tmp_path / 'without'
    paths = write_trajectories(table, None, str(out), ['EPA_car'])
    assert paths == [str(out / 'metric_trajectories.png')]
    assert sorted(p.name for p in out.iterdir()) == ['metric_trajectories.png']
    assert drawn.pop() == (['EPA_car'], {})
    # No structure and no metrics named: every metric of the table.
    write_trajectories(table, None, str(out))
    assert drawn.pop() == (table.metrics, {})


def test_one_experiment_and_epoch_twice_is_refused():
    twice = [
        CheckpointMetrics('a', 3, {'plan_L2_avg': v}, sources=[f'f{v}'])
        for v in (1.0, 2.0)
    ]
    with pytest.raises(ValueError, match="experiment 'a' epoch 3 given twice"):
        MetricTable.from_checkpoints(twice)


def test_metric_constant_over_all_checkpoints_is_refused():
    rows = [
        CheckpointMetrics('a', n, {
            'plan_L2_avg': float(n),
            'EPA_car': 0.5
        }) for n in range(3)
    ]
    with pytest.raises(
            ValueError, match=r"\['EPA_car'\] take one value over all"):
        metric_structure(
            MetricTable.from_checkpoints(rows), ['plan_L2_avg', 'EPA_car'],
            collision=None)


def test_metric_constant_within_every_experiment_is_refused():
    """A metric that differs between experiments but never within one has
    nothing left once the series means are removed."""
    rows = [
        CheckpointMetrics(e, n, {
            'plan_L2_avg': float(n + 3 * k),
            'EPA_car': float(k)
        }) for k, e in enumerate(('a', 'b')) for n in range(3)
    ]
    with pytest.raises(
            ValueError, match=r"\['EPA_car'\] do not change within any"):
        metric_structure(
            MetricTable.from_checkpoints(rows), ['plan_L2_avg', 'EPA_car'],
            collision=None)
