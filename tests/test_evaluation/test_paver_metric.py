"""PaverMetric: hand-computed values, empty inputs, 1 vs 2 gloo processes."""
import math
import pickle
import socket

import numpy as np
import pytest
import torch
from mmengine.structures import BaseDataElement

from projects.paver.evaluation import PaverMetric

NAN = float('nan')


def _bce(x: float, y: float) -> float:
    p = 1.0 / (1.0 + math.exp(-x))
    return -(y * math.log(p) + (1 - y) * math.log(1 - p))


def _sample(risk_logit,
            risk,
            valid,
            unknown_logit=None,
            unknown=None,
            corridor=None,
            token='a',
            scene='s0',
            as_dict=True):
    t = lambda v, dt=torch.float32: torch.tensor(v, dtype=dt)  # noqa: E731
    unknown_logit = risk_logit if unknown_logit is None else unknown_logit
    unknown = risk if unknown is None else unknown
    pred = BaseDataElement(
        risk_logit=t(risk_logit), unknown_logit=t(unknown_logit))
    gt = BaseDataElement(
        risk_target=t(risk),
        unknown_target=t(unknown),
        target_valid=t(valid, torch.bool))
    if corridor is not None:
        gt.corridor_mask = t(corridor, torch.bool)
    sample = BaseDataElement(metainfo=dict(token=token, scene_token=scene))
    sample.pred_paver = pred
    sample.gt_paver = gt
    # mmengine's Evaluator hands metrics ``to_dict()`` outputs.
    return sample.to_dict() if as_dict else sample


def _fixed_samples():
    a = _sample([[0., 2.], [1., -1.]], [[0., 1.], [.5, NAN]],
                [[True, True], [True, False]],
                unknown_logit=[[0., -1.], [0., 5.]],
                unknown=[[.5, 0.], [1., NAN]],
                corridor=[[1, 1], [0, 0]],
                token='a',
                scene='s0')
    b = _sample([[1., 0.], [3., 3.]], [[0., 0.], [1., .25]],
                [[True, True], [True, True]],
                unknown_logit=[[0., 0.], [0., 0.]],
                unknown=[[0., 0.], [0., 1.]],
                corridor=[[0, 1], [0, 0]],
                token='b',
                scene='s1',
                as_dict=False)
    return [a, b]


def _evaluate(samples, **kwargs):
    metric = PaverMetric(**kwargs)
    metric.process({}, samples)
    return metric.evaluate(len(samples))


def test_metric_hand_computed():
    m = _evaluate(_fixed_samples())
    risk = [(0, 0), (2, 1), (1, .5), (1, 0), (0, 0), (3, 1), (3, .25)]
    unk = [(0, .5), (-1, 0), (0, 1), (0, 0), (0, 0), (0, 0), (0, 1)]
    risk_bce = np.mean([_bce(*e) for e in risk])
    unk_bce = np.mean([_bce(*e) for e in unk])
    assert m['paver/risk_bce'] == pytest.approx(risk_bce, rel=1e-6)
    assert m['paver/unknown_bce'] == pytest.approx(unk_bce, rel=1e-6)
    assert m['paver/loss'] == pytest.approx(risk_bce + 0.5 * unk_bce, rel=1e-6)
    sig = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    assert m['paver/risk_mae'] == pytest.approx(
        np.mean([abs(sig(x) - y) for x, y in risk]), rel=1e-6)
    # Pooled: positives scored 2, 1, 3, 3 vs negatives 0, 1, 0: one tie ->
    # 11.5 / 12.
    assert m['paver/risk_auroc_pooled'] == pytest.approx(11.5 / 12)
    # Per horizon: t=1 3.5 / 4 (below), t=2 positives 2, 3 vs negative 0: 1.
    assert m['paver/risk_auroc'] == pytest.approx((3.5 / 4 + 1.0) / 2)
    assert m['paver/risk_auroc_horizons'] == 2
    # The horizon index alone: positives at t = 2, 1, 1, 2 vs negatives at
    # t = 1, 1, 2 -> (2 * 2.5 + 2 * 1) / 12.
    assert m['paver/risk_auroc_horizon_index'] == pytest.approx(7 / 12)
    # Unknown positives at logits 0, 0, 0 vs negatives -1, 0, 0, 0:
    # each positive beats -1 and ties three -> (1 + 1.5) / 4 per positive.
    assert m['paver/unknown_auroc_pooled'] == pytest.approx(2.5 / 4)
    assert m['paver/unknown_auroc_t1'] == pytest.approx(0.5)
    assert m['paver/unknown_auroc'] == pytest.approx((0.5 + 0.75) / 2)
    # Baselines next to the BCE: the constant mean-target predictor and the
    # entropy floor of the soft targets, over the same 7 entries.
    ys = np.array([y for _, y in risk])
    mean_y = ys.mean()
    assert m['paver/risk_bce_const'] == pytest.approx(
        np.mean([
            -(y * math.log(mean_y) + (1 - y) * math.log(1 - mean_y))
            for y in ys
        ]),
        rel=1e-9)
    h = lambda p: -(p * math.log(p) + (1 - p) * math.log(1 - p))  # noqa
    assert m['paver/risk_bce_floor'] == pytest.approx(
        (h(.5) + h(.25)) / 7, rel=1e-9)
    assert m['paver/unknown_bce_floor'] == pytest.approx(h(.5) / 7, rel=1e-9)
    assert m['paver/risk_pos_fraction'] == pytest.approx(4 / 7)
    assert m['paver/valid_fraction'] == pytest.approx(7 / 8)
    assert m['paver/coverage'] == pytest.approx((0.5 + 0.25) / 2)
    assert m['paver/num_samples'] == 2 and m['paver/num_valid'] == 7
    # Horizon t = 1 (column 0): risk (0, F), (1, T), (1, F), (3, T).
    assert m['paver/risk_auroc_t1'] == pytest.approx(3.5 / 4)
    assert m['paver/valid_fraction_t2'] == pytest.approx(3 / 4)
    assert m['paver/risk_bce_t2'] == pytest.approx(
        np.mean([_bce(2, 1), _bce(0, 0), _bce(3, .25)]), rel=1e-6)


def test_metric_no_valid_entry_gives_documented_nans():
    samples = [
        _sample([[0., 1.]], [[NAN, NAN]], [[False, False]], corridor=[[0, 0]])
    ]
    m = _evaluate(samples)
    assert m['paver/valid_fraction'] == 0.0
    assert m['paver/num_valid'] == 0
    assert m['paver/coverage'] == 0.0
    for key in ('risk_bce', 'unknown_bce', 'risk_mae', 'risk_auroc',
                'unknown_auroc', 'loss', 'risk_bce_t1'):
        assert math.isnan(m[f'paver/{key}']), key


def test_metric_single_class_auroc_nan_but_bce_defined():
    samples = [_sample([[0., 1.]], [[0., 0.]], [[True, True]])]
    m = _evaluate(samples, per_horizon=False)
    assert math.isnan(m['paver/risk_auroc'])
    assert m['paver/risk_auroc_horizons'] == 0
    assert math.isnan(m['paver/risk_auroc_pooled'])
    # A constant target: the constant predictor and the floor are both 0.
    assert m['paver/risk_bce_const'] == 0 and m['paver/risk_bce_floor'] == 0
    assert m['paver/risk_bce'] == pytest.approx(
        (_bce(0, 0) + _bce(1, 0)) / 2, rel=1e-6)
    assert math.isnan(m['paver/coverage'])  # no corridor_mask given
    assert 'paver/risk_bce_t1' not in m


def test_metric_no_samples_does_not_crash():
    metric = PaverMetric(per_horizon=True)
    m = metric.compute_metrics([])
    assert m['num_samples'] == 0 and math.isnan(m['risk_bce'])


def test_metric_takes_targets_from_batch_or_prediction():
    sample = _fixed_samples()[1]  # BaseDataElement
    ref = _evaluate([sample])
    out = sample.to_dict()
    gt = out.pop('gt_paver')
    metric = PaverMetric()
    metric.process(
        {'data_samples': [BaseDataElement(gt_paver=BaseDataElement(**gt))]},
        [out])
    assert metric.evaluate(1) == pytest.approx(ref, nan_ok=True)
    out['pred_paver'].update(
        risk_target=gt['risk_target'],
        unknown_target=gt['unknown_target'],
        target_valid=gt['target_valid'])
    from_pred = _evaluate([out])
    assert math.isnan(from_pred.pop('paver/coverage'))  # no corridor there
    ref.pop('paver/coverage')
    assert from_pred == pytest.approx(ref, nan_ok=True)


def test_metric_errors_name_the_field():
    sample = _fixed_samples()[0]
    bad = dict(sample, pred_paver=dict(risk_logit=torch.zeros(3, 2)))
    with pytest.raises(KeyError, match='unknown_logit'):
        PaverMetric().process({}, [bad])
    bad = dict(
        sample,
        pred_paver=dict(
            risk_logit=torch.zeros(3, 2), unknown_logit=torch.zeros(2, 2)))
    with pytest.raises(ValueError, match=r"'risk_logit' has shape \(3, 2\)"):
        PaverMetric().process({}, [bad])
    with pytest.raises(KeyError, match='pred_paver'):
        PaverMetric().process({}, [{'gt_paver': {}}])


# --------------------------------------------------------------- distributed
def _random_samples(num: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(num):
        valid = rng.random((3, 4)) > 0.3
        risk = np.where(valid, rng.random((3, 4)).round(1), NAN)
        out.append(
            _sample(
                rng.normal(size=(3, 4)).tolist(),
                risk.tolist(),
                valid.tolist(),
                unknown_logit=rng.normal(size=(3, 4)).tolist(),
                unknown=np.where(valid,
                                 rng.random((3, 4)) > .5, NAN).tolist(),
                corridor=(rng.random((4, 4)) > .7).tolist(),
                token=f't{i:02d}',
                scene=f's{i % 3}'))
    return out


def _dist_worker(rank: int, world_size: int, port: int, num: int,
                 collect_dir: str, out_file: str) -> None:
    import torch.distributed as dist
    dist.init_process_group(
        'gloo',
        init_method=f'tcp://127.0.0.1:{port}',
        rank=rank,
        world_size=world_size)
    try:
        samples = _random_samples(num)
        metric = PaverMetric(collect_dir=collect_dir)
        # DistributedSampler's interleaved shards; the last rank is padded
        # with a repeat like the sampler does, and dropped by ``size``.
        shard = samples[rank::world_size]
        if len(shard) < -(-num // world_size):
            shard = shard + samples[:1]
        for k in range(0, len(shard), 2):  # batches of 2
            metric.process({}, shard[k:k + 2])
        result = metric.evaluate(num)
        if rank == 0:
            with open(out_file, 'wb') as f:
                pickle.dump(result, f)
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_metric_one_vs_two_gloo_processes(tmp_path):
    num = 7  # odd: the second shard is padded
    single = _evaluate(_random_samples(num))
    out_file = str(tmp_path / 'dist.pkl')
    torch.multiprocessing.spawn(
        _dist_worker,
        args=(2, _free_port(), num, str(tmp_path / 'collect'), out_file),
        nprocs=2,
        join=True)
    with open(out_file, 'rb') as f:
        dist_result = pickle.load(f)
    assert sorted(dist_result) == sorted(single)
    for key, value in single.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(dist_result[key]), key
        else:
            assert dist_result[key] == value, key
    assert single['paver/num_samples'] == num


def record_log(monkeypatch, module=None) -> list:
    """The messages a metric module (default PaverMetric's) logs from now
    on (its print_log replaced by a recorder)."""
    if module is None:
        import projects.paver.evaluation.paver_metric as module
    logged = []
    monkeypatch.setattr(module, 'print_log',
                        lambda msg, **kwargs: logged.append(msg))
    return logged


def test_metric_auroc_skips_one_class_horizons_and_says_so(monkeypatch):
    logged = record_log(monkeypatch)
    # Column 0 holds both classes, column 1 only negatives.
    samples = [
        _sample([[2., 0.], [-1., 1.]], [[1., 0.], [0., 0.]],
                [[True, True], [True, True]])
    ]
    m = _evaluate(samples)
    assert m['paver/risk_auroc_horizons'] == 1
    assert m['paver/risk_auroc'] == m['paver/risk_auroc_t1'] == 1.0
    assert math.isnan(m['paver/risk_auroc_t2'])
    assert 'risk AUROC skips t=2 (one class only)' in logged[-1]
    assert 'positives are target > 0' in logged[-1]


# ------------------------------------------------- the printed table, inputs
#: The table's columns: header, metric key, scale.
# yapf: disable
TABLE_COLUMNS = (
    ('valid %', 'valid_fraction', 100),
    ('risk BCE', 'risk_bce', 1),
    ('const', 'risk_bce_const', 1),
    ('floor', 'risk_bce_floor', 1),
    ('risk AUROC', 'risk_auroc', 1),
    ('unk BCE', 'unknown_bce', 1),
    ('const', 'unknown_bce_const', 1),
    ('floor', 'unknown_bce_floor', 1),
    ('unk AUROC', 'unknown_auroc', 1),
)
# yapf: enable


def test_printed_table_holds_the_returned_metrics(monkeypatch):
    """Every cell of the logged table is its metric (per horizon: the
    ``_t{t}`` value) at 4 decimals, labels left-aligned and numbers
    right-aligned, then the counts and the coverage in percent."""
    logged = record_log(monkeypatch)
    m = _evaluate(_fixed_samples())
    text = logged[-1]
    lines = text.splitlines()
    assert lines[0].startswith('+PAVER action-target metrics-')
    rows = [[c for c in ln.split('|')[1:-1]] for ln in lines
            if ln.startswith('|')]
    widths = [len(c) - 2 for c in rows[0]]
    want = [['horizon', *[h for h, _, _ in TABLE_COLUMNS]]]
    for label, suffix in (('all', ''), ('t=1', '_t1'), ('t=2', '_t2')):
        want.append([label] + [
            f'{m[f"paver/{key}{suffix}"] * scale:.4f}'
            for _, key, scale in TABLE_COLUMNS
        ])
    assert len(rows) == len(want) == 4
    for got, cells in zip(rows, want):
        assert got[0] == f' {cells[0].ljust(widths[0])} ', got
        assert got[1:] == [
            f' {cell.rjust(w)} ' for cell, w in zip(cells[1:], widths[1:])
        ], got
    # Headers wider and narrower than the numbers: the alignment shows.
    assert widths[0] > len('all') and widths[-1] > len('1.0000')
    assert widths[1] > len('valid %')
    assert want[1][1] == '87.5000'  # 7 of 8 entries valid
    assert ('samples 2, valid entries 7, corridor coverage 37.50 % of BEV '
            'cells') in lines
    assert 'no results' not in text


def test_no_results_logs_so_and_has_no_horizon_rows(monkeypatch):
    logged = record_log(monkeypatch)
    m = PaverMetric(per_horizon=True).compute_metrics([])
    assert logged[0] == 'PaverMetric: no results to evaluate'
    assert m['num_samples'] == 0 and m['num_valid'] == 0
    assert not [k for k in m if k.endswith('_t1')]
    assert m['risk_auroc_horizons'] == m['unknown_auroc_horizons'] == 0
    assert 'skips' not in logged[-1] and '\n| t=1' not in logged[-1]


def test_samples_of_other_query_counts_keep_their_horizons():
    """S differs between samples (1 and 3 queries, T = 2): column t of each
    sample is horizon t + 1."""
    a = _sample([[0., 2.]], [[0., 1.]], [[True, True]], token='a')
    b = _sample([[1., 3.], [-1., 0.5], [2., -2.]],
                [[1., .25], [0., 1.], [.5, 0.]], [[True, True]] * 3,
                token='b')
    m = _evaluate([a, b])
    first = [(0, 0), (1, 1), (-1, 0), (2, .5)]
    second = [(2, 1), (3, .25), (.5, 1), (-2, 0)]
    for t, entries in ((1, first), (2, second)):
        assert m[f'paver/risk_bce_t{t}'] == pytest.approx(
            np.mean([_bce(*e) for e in entries]), rel=1e-6)
    assert m['paver/num_valid'] == 8


def test_process_reads_numpy_and_lists_and_stores_typed_arrays():
    """Outputs given as numpy arrays and lists (no tensors) are read; the
    stored arrays are float32 logits and targets and a bool mask, with
    the sample's tokens; ``gt_paver`` of the batch is preferred to the
    copy in ``pred_paver``."""
    sample = _fixed_samples()[0]
    ref = _evaluate([sample])
    plain = dict(
        token='a',
        scene_token='s0',
        pred_paver={
            k: v.numpy().astype(np.float64)
            for k, v in sample['pred_paver'].items()
        },
        gt_paver={
            k: v.numpy().astype(
                np.float64 if v.is_floating_point() else np.int64).tolist()
            for k, v in sample['gt_paver'].items()
        })
    metric = PaverMetric()
    metric.process({}, [plain])
    item, = metric.results
    for name in ('risk_logit', 'unknown_logit', 'risk_target',
                 'unknown_target'):
        assert item[name].dtype == np.float32, name
    assert item['target_valid'].dtype == bool
    assert (item['token'], item['scene_token']) == ('a', 's0')
    assert metric.evaluate(1) == pytest.approx(ref, nan_ok=True)
    # The batch's targets win over pred_paver's copy (here: all zeros).
    copy = dict(sample)
    gt = copy.pop('gt_paver')
    copy['pred_paver'] = dict(
        sample['pred_paver'],
        risk_target=torch.zeros(2, 2),
        unknown_target=torch.zeros(2, 2),
        target_valid=torch.ones(2, 2, dtype=torch.bool))
    metric = PaverMetric()
    metric.process({'data_samples': [dict(gt_paver=gt)]}, [copy])
    assert metric.evaluate(1) == pytest.approx(ref, nan_ok=True)


def test_unknown_target_of_another_shape_is_named():
    sample = _fixed_samples()[0]
    bad = dict(
        sample,
        gt_paver=dict(sample['gt_paver'], unknown_target=torch.zeros(2, 3)))
    with pytest.raises(
            ValueError, match=r"'unknown_target' has shape \(2, 3\)"):
        PaverMetric().process({}, [bad])
