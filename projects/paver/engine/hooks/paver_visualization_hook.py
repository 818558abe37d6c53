"""Pictures of PAVER's evidence, corridor, targets and predictions in the logs."""
import copy
import os
import os.path as osp
from typing import Dict, Optional, Sequence

import cv2
import numpy as np
import torch
from mmengine.dist import is_main_process
from mmengine.hooks import Hook
from mmengine.model import is_model_wrapper

from mmdet3d.registry import HOOKS

__all__ = ['PaverVisualizationHook', 'render_paver_sample']


def _numpy(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def _masked_bce(logit: np.ndarray, target: np.ndarray,
                valid: np.ndarray) -> float:
    """Mean BCE-with-logits over valid entries (nan when none is valid)."""
    if not valid.any():
        return float('nan')
    x = logit[valid].astype(np.float64)
    y = target[valid].astype(np.float64)
    # max(x, 0) - x y + log(1 + exp(-|x|)): stable for large |x|.
    return float(np.mean(np.maximum(x, 0) - x * y + np.log1p(np.exp(-np.abs(x)))))


def render_paver_sample(gt: Dict[str, np.ndarray],
                        pred: Optional[Dict[str, np.ndarray]] = None,
                        point_cloud_range: Sequence[float] = (-15., -30., -2.,
                                                              15., 30., 2.),
                        lidar2ego: Optional[np.ndarray] = None,
                        title: str = '',
                        dpi: int = 80) -> np.ndarray:
    """Draw one sample's evidence, corridor, targets and predictions.

    Panels (BEV, LiDAR frame, x right, y forward up; colours of
    ``tools/visualize_targets.py`` through :mod:`projects.paver.visualization`):
    evidence map (unknown grey, free white, occupied black) with the corridor
    tinted cyan, every rollout and the ego footprint; then risk target, risk
    prediction, unknown target, unknown prediction at the action centres
    (colour 0..1, invalid entries as grey crosses) over the faded map.
    Without ``pred`` the prediction panels are left out.

    Args:
        gt (dict): ``evidence_map`` (H, W) uint8, ``corridor_mask`` (H, W)
            bool, ``centers`` (S, T, 2) LiDAR frame metres, ``risk``,
            ``unknown`` (S, T) in [0, 1], ``valid`` (S, T) bool (numpy or
            torch).
        pred (dict, optional): ``risk``, ``unknown`` (S, T) probabilities;
            with ``risk_logit`` / ``unknown_logit`` the titles give the BCE
            over valid entries.
        point_cloud_range (Sequence[float]): BEV range, LiDAR frame, metres.
        lidar2ego (np.ndarray, optional): (4, 4), places the ego footprint
            and the rollout origin; nominal nuScenes mount when None.
        title (str): Figure title.
        dpi (int): Resolution (the figure is 2.5 x 5.6 inches per panel).

    Returns:
        np.ndarray: RGB image (H_img, W_img, 3) uint8.
    """
    from matplotlib.figure import Figure

    from projects.paver.visualization import (draw_ego, draw_evidence,
                                              draw_rollouts, figure_to_rgb)

    for key in ('evidence_map', 'corridor_mask', 'centers', 'risk', 'unknown',
                'valid'):
        if key not in gt:
            raise KeyError(f'render_paver_sample: gt has no {key!r} (found '
                           f'{sorted(gt)})')
    g = {k: _numpy(v) for k, v in gt.items()}
    p = None if pred is None else {k: _numpy(v) for k, v in pred.items()}
    valid = g['valid'].astype(bool)
    if g['centers'].shape[-1:] != (2, ) or g['centers'].shape[:-1] != valid.shape:
        raise ValueError('render_paver_sample: centers must be (S, T, 2) and '
                         f'valid (S, T), got {g["centers"].shape}, {valid.shape}')
    centers, flat_valid = g['centers'].reshape(-1, 2), valid.reshape(-1)
    panels = [('risk target', g['risk'], None), ('unknown target', g['unknown'], None)]
    if p is not None:
        panels.insert(1, ('risk predicted', p['risk'],
                          _masked_bce(p['risk_logit'], g['risk'], valid)
                          if 'risk_logit' in p else None))
        panels.append(('unknown predicted', p['unknown'],
                       _masked_bce(p['unknown_logit'], g['unknown'], valid)
                       if 'unknown_logit' in p else None))
    # Figure, not pyplot: no global state and no backend switch in the trainer.
    fig = Figure(figsize=(2.5 * (1 + len(panels)), 5.6), dpi=dpi)
    axes = fig.subplots(1, 1 + len(panels), sharex=True, sharey=True)
    corridor = g['corridor_mask'].astype(bool)
    draw_evidence(axes[0], g['evidence_map'], corridor, point_cloud_range)
    draw_rollouts(axes[0], g['centers'], lidar2ego)
    axes[0].set_title(f'evidence + corridor\n{int(corridor.sum())} cells '
                      f'({100.0 * corridor.mean():.2f} %)', fontsize=8)
    scatter = None
    for ax, (name, values, bce) in zip(axes[1:], panels):
        draw_evidence(ax, g['evidence_map'], corridor, point_cloud_range, alpha=0.45)
        vals = _numpy(values).reshape(-1)
        scatter = ax.scatter(centers[flat_valid, 0], centers[flat_valid, 1],
                             c=vals[flat_valid], cmap='plasma', vmin=0.0, vmax=1.0,
                             s=14, edgecolors='none', zorder=3)
        if (~flat_valid).any():
            ax.scatter(centers[~flat_valid, 0], centers[~flat_valid, 1],
                       marker='x', color='0.5', s=8, linewidths=0.6, zorder=3)
        mean = float(vals[flat_valid].mean()) if flat_valid.any() else float('nan')
        sub = f'mean {mean:.3f}' + ('' if bce is None else f', BCE {bce:.3f}')
        ax.set_title(f'{name}\n{sub}', fontsize=8)
    for ax in axes:
        draw_ego(ax, lidar2ego)
        ax.tick_params(labelsize=6)
    axes[0].set_ylabel('LiDAR y (m, forward)', fontsize=7)
    # Fixed margins and a separate colour-bar axis keep all panels one size.
    fig.subplots_adjust(left=0.05, right=0.93, bottom=0.06, top=0.86, wspace=0.12)
    if scatter is not None:
        fig.colorbar(scatter, cax=fig.add_axes([0.945, 0.2, 0.012, 0.55]))
    if title:
        fig.suptitle(title, fontsize=9)
    return figure_to_rgb(fig)


def _slice_batch(data_batch: dict, index: int) -> dict:
    """Sample ``index`` of a collated batch as a batch of one."""

    def take(value):
        if isinstance(value, torch.Tensor):
            return value[index:index + 1]
        if isinstance(value, (list, tuple)):
            return [value[index]]
        if isinstance(value, dict):
            return {k: take(v) for k, v in value.items()}
        return value

    out = {k: take(v) for k, v in data_batch.items() if k != 'data_samples'}
    # A copy, so predict() does not write pred_paver into the training batch.
    out['data_samples'] = [copy.deepcopy(data_batch['data_samples'][index])]
    return out


@HOOKS.register_module()
class PaverVisualizationHook(Hook):
    """Writes a picture of one sample's evidence map, corridor, targets and
    predictions every ``interval`` training iterations (and in validation).

    Training: the sample ``sample_index`` of the current batch; predictions
    come from the model's ``test_step`` on that sample alone, in eval mode
    without gradients (train mode is restored after), so the optimiser state,
    the gradients and the batch are untouched. Validation / test: the
    predictions the loop already made (``outputs``) on every
    ``val_interval``-th batch.

    The picture (RGB, see :func:`render_paver_sample`) goes to
    ``<work_dir>/<out_dir>/{train,val}_iter_*.png`` and to every visualizer
    backend through ``runner.visualizer.add_image`` (TensorBoard with
    ``TensorboardVisBackend``), as ``paver_train`` / ``paver_val_batch<i>``
    at step ``runner.iter + 1`` (train) or ``runner.iter`` (val). Only the
    main process draws.

    Args:
        interval (int): Training iterations between pictures; 0 disables.
        val_interval (int): Validation / test batches between pictures; 0
            disables.
        max_val_images (int): Pictures per validation / test run.
        sample_index (int): Sample of the batch to draw (clipped to the batch).
        with_predictions (bool): Run the model in training for the
            prediction panels (one extra single-sample forward pass).
        out_dir (str, optional): Folder under the work dir; None writes to
            the visualizer backends only.
        point_cloud_range (Sequence[float]): BEV range, LiDAR frame, metres.
        dpi (int): Picture resolution.
    """

    priority = 'LOW'

    def __init__(self,
                 interval: int = 500,
                 val_interval: int = 50,
                 max_val_images: int = 1,
                 sample_index: int = 0,
                 with_predictions: bool = True,
                 out_dir: Optional[str] = 'paver_vis',
                 point_cloud_range: Sequence[float] = (-15., -30., -2., 15.,
                                                       30., 2.),
                 dpi: int = 80) -> None:
        if interval < 0 or val_interval < 0 or max_val_images < 0 or sample_index < 0:
            raise ValueError('interval, val_interval, max_val_images and '
                             'sample_index must be >= 0, got '
                             f'{interval}, {val_interval}, {max_val_images}, '
                             f'{sample_index}')
        if len(point_cloud_range) != 6:
            raise ValueError('point_cloud_range must have 6 values, got '
                             f'{point_cloud_range!r}')
        self.interval = int(interval)
        self.val_interval = int(val_interval)
        self.max_val_images = int(max_val_images)
        self.sample_index = int(sample_index)
        self.with_predictions = with_predictions
        self.out_dir = out_dir
        self.point_cloud_range = tuple(float(v) for v in point_cloud_range)
        self.dpi = int(dpi)
        self._val_drawn = 0

    # ---------------------------------------------------------------- helpers
    def _predict(self, runner, data_batch: dict, index: int):
        model = runner.model.module if is_model_wrapper(runner.model) else runner.model
        was_training = model.training
        model.eval()
        try:
            with torch.no_grad():
                outputs = model.test_step(_slice_batch(data_batch, index))
        finally:
            model.train(was_training)
        return outputs[0].pred_paver

    def _publish(self, runner, image: np.ndarray, name: str, step: int,
                 file_name: str) -> Optional[str]:
        path = None
        if self.out_dir:
            folder = osp.join(runner.work_dir, self.out_dir)
            os.makedirs(folder, exist_ok=True)
            path = osp.join(folder, file_name)
            if not cv2.imwrite(path, image[..., ::-1]):  # RGB -> BGR
                raise IOError(f'PaverVisualizationHook: could not write {path}')
        runner.visualizer.add_image(name, image, step=step)
        return path

    @staticmethod
    def _gt_of(sample, where: str) -> dict:
        if 'gt_paver' not in sample:
            raise KeyError(f'PaverVisualizationHook: the {where} data sample has '
                           'no gt_paver (pack with PaverPack3DInputs)')
        gt = sample.gt_paver
        return {k: gt.get(k) for k in gt.keys()}

    # ------------------------------------------------------------------ hooks
    def after_train_iter(self, runner, batch_idx: int, data_batch: dict = None,
                         outputs: Optional[dict] = None) -> None:
        if not (self.interval and self.every_n_train_iters(runner, self.interval)
                and is_main_process() and data_batch):
            return
        samples = data_batch['data_samples']
        index = min(self.sample_index, len(samples) - 1)
        gt = self._gt_of(samples[index], 'training')
        pred = None
        if self.with_predictions:
            pred_el = self._predict(runner, data_batch, index)
            pred = {k: pred_el.get(k) for k in pred_el.keys()}
        step = runner.iter + 1
        meta = samples[index].metainfo
        image = render_paver_sample(gt, pred, self.point_cloud_range,
                                    meta.get('lidar2ego'),
                                    f'train iter {step}  {meta.get("token", "")}',
                                    self.dpi)
        self._publish(runner, image, 'paver_train', step,
                      f'train_iter_{step:07d}.png')

    def before_val_epoch(self, runner) -> None:
        self._val_drawn = 0

    def before_test_epoch(self, runner) -> None:
        self._val_drawn = 0

    def _after_eval_iter(self, runner, batch_idx: int, outputs, mode: str) -> None:
        if not (self.val_interval and batch_idx % self.val_interval == 0
                and self._val_drawn < self.max_val_images and is_main_process()
                and outputs):
            return
        index = min(self.sample_index, len(outputs) - 1)
        sample = outputs[index]
        gt = self._gt_of(sample, mode)
        pred = None
        if 'pred_paver' in sample:
            pred = {k: sample.pred_paver.get(k) for k in sample.pred_paver.keys()}
        step = runner.iter
        meta = sample.metainfo
        image = render_paver_sample(gt, pred, self.point_cloud_range,
                                    meta.get('lidar2ego'),
                                    f'{mode} batch {batch_idx} (train iter {step})'
                                    f'  {meta.get("token", "")}', self.dpi)
        self._publish(runner, image, f'paver_{mode}_batch{batch_idx}', step,
                      f'{mode}_iter_{step:07d}_batch_{batch_idx:05d}.png')
        self._val_drawn += 1

    def after_val_iter(self, runner, batch_idx: int, data_batch: dict = None,
                       outputs: Optional[Sequence] = None) -> None:
        self._after_eval_iter(runner, batch_idx, outputs, 'val')

    def after_test_iter(self, runner, batch_idx: int, data_batch: dict = None,
                        outputs: Optional[Sequence] = None) -> None:
        self._after_eval_iter(runner, batch_idx, outputs, 'test')
