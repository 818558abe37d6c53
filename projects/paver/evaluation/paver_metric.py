"""PAVER's action-target metric for the mmengine test / validation loop."""
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
from mmengine.evaluator import BaseMetric
from mmengine.logging import print_log
from scipy.special import xlogy
from terminaltables import AsciiTable

from mmdet3d.registry import METRICS
from .stats import bce_with_logits, binary_auroc, safe_mean, sigmoid

_PRED_FIELDS = ('risk_logit', 'unknown_logit')
_GT_FIELDS = ('risk_target', 'unknown_target', 'target_valid')


def _field(container: Any, name: str, default: Any = None) -> Any:
    """``container[name]`` for dicts (what mmengine's Evaluator passes after
    ``to_dict()``), ``getattr`` for data elements."""
    if container is None:
        return default
    if isinstance(container, dict):
        return container.get(name, default)
    return getattr(container, name, default)


def _to_numpy(value: Any) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


@METRICS.register_module()
class PaverMetric(BaseMetric):
    """Risk / unknown quality of PAVER's head on the sparse action targets.

    Per data sample the model output must hold ``pred_paver`` with
    ``risk_logit`` and ``unknown_logit`` (S, T) and the sample must hold
    ``gt_paver`` with ``risk_target``, ``unknown_target`` (S, T) float in
    [0, 1], ``target_valid`` (S, T) bool and optionally ``corridor_mask``
    (H, W) bool. When the model output lacks ``gt_paver`` it is taken from
    ``data_batch['data_samples']``, else from the same three fields of
    ``pred_paver``.
    Targets of invalid entries may be NaN (0 / 0); they are never read.

    Metrics (all over valid entries, pooled over samples, entry-weighted):

    - ``risk_bce``, ``unknown_bce``: ``BCEWithLogits`` against the soft
      targets (nats); ``loss = risk_bce + unknown_weight * unknown_bce`` is
      the pretraining objective.
    - ``risk_bce_const``, ``unknown_bce_const``: the BCE of the constant
      predictor that always answers the mean target of the same entries: an
      encoder that does not beat it has learnt nothing per entry.
    - ``risk_bce_floor``, ``unknown_bce_floor``: the entropy floor, the mean
      binary entropy of the soft targets (the BCE of a perfect predictor).
    - ``risk_mae``, ``unknown_mae``: mean ``|sigmoid(logit) - target|``.
    - ``risk_auroc``, ``unknown_auroc``: ROC-AUC of the binarised target
      (``target > positive_threshold``, i.e. any occupied / unknown query)
      scored by the logit, computed per horizon step and averaged over the
      steps whose entries hold both classes (ties count one half); the
      number averaged is ``*_auroc_horizons`` and the log names the steps
      skipped. Later poses are riskier, so a pooled AUROC mostly measures
      the horizon: ``*_auroc_pooled`` is that pooled figure and
      ``*_auroc_horizon_index`` the pooled AUROC of the horizon index alone,
      the baseline it must be read against.
    - ``risk_pos_fraction``, ``unknown_pos_fraction``: share of positives.
    - ``valid_fraction``: valid entries / all S*T entries.
    - ``coverage``: mean over samples of the share of BEV cells inside the
      corridor mask (``nan`` if no sample has a ``corridor_mask``).
    - With ``per_horizon``: the same per horizon step, suffix ``_t{t}``,
      t = 1..T (column t-1 of the (S, T) arrays).

    Undefined values are ``nan``, never a crash: every mean over zero valid
    entries, and every AUROC whose labels hold one class only.

    Results are gathered across ranks by mmengine's ``collect_results``
    and sorted by (scene_token, token) before reduction, so 1 and N processes
    give the same numbers.

    Args:
        unknown_weight (float): Weight of the unknown BCE in ``loss`` (the
            paper's 0.5).
        positive_threshold (float): A target above it is a positive for the
            AUROC (0: any occupied / unknown query).
        per_horizon (bool): Also report per-horizon metrics.
        collect_device (str): 'cpu' or 'gpu', see ``BaseMetric``.
        prefix (str, optional): Metric name prefix, default ``'paver'``.
        collect_dir (str, optional): Shared folder for
            ``collect_device='cpu'``.
    """

    default_prefix: Optional[str] = 'paver'

    def __init__(self,
                 unknown_weight: float = 0.5,
                 positive_threshold: float = 0.0,
                 per_horizon: bool = True,
                 collect_device: str = 'cpu',
                 prefix: Optional[str] = None,
                 collect_dir: Optional[str] = None) -> None:
        super().__init__(
            collect_device=collect_device,
            prefix=prefix,
            collect_dir=collect_dir)
        self.unknown_weight = float(unknown_weight)
        self.positive_threshold = float(positive_threshold)
        self.per_horizon = per_horizon

    # ---------------------------------------------------------------- process
    def process(self, data_batch: Any, data_samples: Sequence[Any]) -> None:
        """Store per-sample numpy arrays of predictions and targets.

        Args:
            data_batch (Any): The dataloader batch; its ``data_samples`` give
                ``gt_paver`` when the outputs do not carry it.
            data_samples (Sequence[dict | Det3DDataSample]): Model outputs.
        """
        batch_samples = _field(data_batch, 'data_samples', None) or ()
        for i, sample in enumerate(data_samples):
            pred = _field(sample, 'pred_paver')
            if pred is None:
                raise KeyError(f'PaverMetric: data sample {i} has no '
                               "'pred_paver' (expected the output of "
                               'PaverPretrainDetector.predict)')
            gt = _field(sample, 'gt_paver')
            if gt is None and i < len(batch_samples):
                gt = _field(batch_samples[i], 'gt_paver')
            if gt is None and _field(pred, 'risk_target') is not None:
                # The detector also copies the targets into pred_paver.
                gt = {name: _field(pred, name) for name in _GT_FIELDS}
            if gt is None:
                raise KeyError(f'PaverMetric: data sample {i} has no '
                               "'gt_paver' (packed by PaverPack3DInputs)")
            item: Dict[str, Any] = {}
            for name in _PRED_FIELDS:
                value = _field(pred, name)
                if value is None:
                    raise KeyError(f"PaverMetric: pred_paver of sample {i} "
                                   f"lacks '{name}'")
                item[name] = _to_numpy(value).astype(np.float32)
            for name in _GT_FIELDS:
                value = _field(gt, name)
                if value is None:
                    raise KeyError(
                        f"PaverMetric: gt_paver of sample {i} lacks "
                        f"'{name}'")
                item[name] = _to_numpy(value)
            item['target_valid'] = item['target_valid'].astype(bool)
            shape = item['target_valid'].shape
            for name in _PRED_FIELDS + _GT_FIELDS[:2]:
                if item[name].shape != shape or len(shape) != 2:
                    raise ValueError(
                        f"PaverMetric: sample {i}: '{name}' has shape "
                        f"{item[name].shape}, expected (S, T) = {shape} like "
                        "gt_paver.target_valid")
            for name in _GT_FIELDS[:2]:
                item[name] = item[name].astype(np.float32)
            mask = _field(gt, 'corridor_mask')
            item['coverage'] = (
                float(_to_numpy(mask).astype(bool).mean())
                if mask is not None else float('nan'))
            item['token'] = str(_field(sample, 'token', '') or '')
            item['scene_token'] = str(_field(sample, 'scene_token', '') or '')
            self.results.append(item)

    # ---------------------------------------------------------------- compute
    def _entry_metrics(self, risk_logit: np.ndarray, unknown_logit: np.ndarray,
                       risk: np.ndarray, unknown: np.ndarray,
                       valid: np.ndarray) -> Dict[str, float]:
        """Metrics over flat entry arrays (all shape (E,))."""
        out: Dict[str, float] = {}
        num_valid = int(valid.sum())
        out['valid_fraction'] = (
            num_valid / valid.size if valid.size else float('nan'))
        for name, logit, target in (('risk', risk_logit, risk),
                                    ('unknown', unknown_logit, unknown)):
            logit, target = logit[valid], target[valid]
            out[f'{name}_bce'] = safe_mean(bce_with_logits(logit, target))
            target = target.astype(np.float64)
            const = safe_mean(target)
            out[f'{name}_bce_const'] = safe_mean(
                -(xlogy(target, const) + xlogy(1 - target, 1 - const)))
            out[f'{name}_bce_floor'] = safe_mean(
                -(xlogy(target, target) + xlogy(1 - target, 1 - target)))
            out[f'{name}_mae'] = safe_mean(np.abs(sigmoid(logit) - target))
            positive = target > self.positive_threshold
            out[f'{name}_auroc'] = binary_auroc(positive, logit)
            out[f'{name}_pos_fraction'] = safe_mean(positive)
        out['loss'] = (
            out['risk_bce'] + self.unknown_weight * out['unknown_bce'])
        return out

    def compute_metrics(self, results: List[dict]) -> Dict[str, float]:
        """Reduce the gathered per-sample results.

        Args:
            results (list[dict]): Items stored by :meth:`process`, from all
                ranks.

        Returns:
            dict[str, float]: See the class docstring for the keys.
        """
        results = sorted(results, key=lambda r: (r['scene_token'], r['token']))
        if not results:
            print_log('PaverMetric: no results to evaluate', logger='current')
        # Flatten (S, T) of each sample; S may differ between samples.
        cat = {
            name:
            (np.concatenate([r[name].reshape(-1)
                             for r in results]) if results else np.zeros(0))
            for name in _PRED_FIELDS + _GT_FIELDS
        }
        cat['target_valid'] = cat['target_valid'].astype(bool)
        horizon = (
            np.concatenate([
                np.broadcast_to(
                    np.arange(r['target_valid'].shape[1]),
                    r['target_valid'].shape).reshape(-1) for r in results
            ]) if results else np.zeros(0, dtype=np.int64))
        args = [cat[n] for n in _PRED_FIELDS + _GT_FIELDS]

        metrics = self._entry_metrics(*args)
        valid = cat['target_valid']
        for name, target in (('risk', cat['risk_target']),
                             ('unknown', cat['unknown_target'])):
            metrics[f'{name}_auroc_pooled'] = metrics.pop(f'{name}_auroc')
            metrics[f'{name}_auroc_horizon_index'] = binary_auroc(
                target[valid] > self.positive_threshold, horizon[valid])
        metrics['num_samples'] = len(results)
        metrics['num_valid'] = int(cat['target_valid'].sum())
        coverages = np.array([r['coverage'] for r in results],
                             dtype=np.float64)
        coverages = coverages[np.isfinite(coverages)]
        metrics['coverage'] = safe_mean(coverages)

        per_horizon = [
            self._entry_metrics(*[a[horizon == t] for a in args])
            for t in range(int(horizon.max()) + 1 if results else 0)
        ]
        notes = []
        for name in ('risk', 'unknown'):
            aurocs = np.array([m[f'{name}_auroc'] for m in per_horizon])
            scored = np.isfinite(aurocs)
            metrics[f'{name}_auroc'] = (
                float(aurocs[scored].mean()) if scored.any() else float('nan'))
            metrics[f'{name}_auroc_horizons'] = int(scored.sum())
            skipped = [f't={t + 1}' for t in np.flatnonzero(~scored)]
            if skipped:
                notes.append(f'{name} AUROC skips {", ".join(skipped)} (one '
                             'class only)')
        rows = [('all', metrics)]
        if self.per_horizon:
            for t, per_t in enumerate(per_horizon):
                rows.append((f't={t + 1}', per_t))
                for key, value in per_t.items():
                    metrics[f'{key}_t{t + 1}'] = value
        print_log(self._table(rows, metrics, notes), logger='current')
        return metrics

    def _table(self,
               rows: List[tuple],
               metrics: Dict[str, float],
               notes: Sequence[str] = ()) -> str:
        """Text table: one row for all entries, one per horizon; each BCE
        beside its constant-predictor baseline and entropy floor."""
        cols = (('valid %', 'valid_fraction',
                 100.0), ('risk BCE', 'risk_bce',
                          1.0), ('const', 'risk_bce_const',
                                 1.0), ('floor', 'risk_bce_floor', 1.0),
                ('risk AUROC', 'risk_auroc',
                 1.0), ('unk BCE', 'unknown_bce',
                        1.0), ('const', 'unknown_bce_const', 1.0),
                ('floor', 'unknown_bce_floor', 1.0), ('unk AUROC',
                                                      'unknown_auroc', 1.0))
        data = [['horizon'] + [c[0] for c in cols]]
        for label, row in rows:
            data.append([label] +
                        [f'{row[key] * scale:.4f}' for _, key, scale in cols])
        table = AsciiTable(data, title='PAVER action-target metrics')
        table.justify_columns = {i: 'right' for i in range(1, len(cols) + 1)}
        lines = [
            table.table, f"samples {metrics['num_samples']}, valid entries "
            f"{metrics['num_valid']}, corridor coverage "
            f"{metrics['coverage'] * 100:.2f} % of BEV cells",
            f'AUROC: positives are target > {self.positive_threshold:g}; '
            "'all' is the mean over horizons (pooled "
            f"{metrics['risk_auroc_pooled']:.4f} risk / "
            f"{metrics['unknown_auroc_pooled']:.4f} unknown, the horizon "
            f"index alone {metrics['risk_auroc_horizon_index']:.4f} / "
            f"{metrics['unknown_auroc_horizon_index']:.4f})"
        ]
        return '\n'.join(lines + list(notes))
