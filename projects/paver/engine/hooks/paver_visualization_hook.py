"""Pictures of PAVER's evidence, corridor, targets and predictions in the
logs."""
import copy
import os
import os.path as osp
from typing import Optional, Sequence

import cv2
import numpy as np
import torch
from mmengine.dist import is_main_process
from mmengine.hooks import Hook
from mmengine.model import is_model_wrapper

from mmdet3d.registry import HOOKS
from ...structures import BEVGrid
from ...structures.bev_grid import GridLike
from ...structures.paver_targets import stack_targets
from ...visualization.paver_sample_renderer import (SAMPLE_FIELDS,
                                                    render_paver_sample)

__all__ = ['PaverVisualizationHook']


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

    The picture (RGB, see
    :func:`projects.paver.visualization.render_paver_sample`) goes to
    ``<work_dir>/<out_dir>/{train,val}_iter_*.png`` and to every visualizer
    backend through ``runner.visualizer.add_image`` (TensorBoard with
    ``TensorboardVisBackend``), as ``paver_train`` / ``paver_val_batch<i>``
    at step ``runner.iter + 1`` (train) or ``runner.iter`` (val). Only the
    main process draws.

    Args:
        bev_grid (BEVGrid | dict, optional): The grid of the evidence map
            and the corridor; None takes the model's (``model.bev_grid``)
            when the run starts.
        interval (int): Training iterations between pictures; 0 disables.
        val_interval (int): Validation / test batches between pictures; 0
            disables.
        max_val_images (int): Pictures per validation / test run.
        sample_index (int): Sample of the batch to draw (clipped to the batch).
        with_predictions (bool): Run the model in training for the
            prediction panels (one extra single-sample forward pass).
        out_dir (str, optional): Folder under the work dir; None writes to
            the visualizer backends only.
        dpi (int): Picture resolution.
    """

    priority = 'LOW'

    def __init__(self,
                 bev_grid: Optional[GridLike] = None,
                 interval: int = 500,
                 val_interval: int = 50,
                 max_val_images: int = 1,
                 sample_index: int = 0,
                 with_predictions: bool = True,
                 out_dir: Optional[str] = 'paver_vis',
                 dpi: int = 80) -> None:
        if min(interval, val_interval, max_val_images, sample_index) < 0:
            raise ValueError('interval, val_interval, max_val_images and '
                             'sample_index must be >= 0, got '
                             f'{interval}, {val_interval}, {max_val_images}, '
                             f'{sample_index}')
        self.interval = int(interval)
        self.val_interval = int(val_interval)
        self.max_val_images = int(max_val_images)
        self.sample_index = int(sample_index)
        self.with_predictions = with_predictions
        self.out_dir = out_dir
        self.bev_grid = None if bev_grid is None else BEVGrid.build(bev_grid)
        self.dpi = int(dpi)
        self._val_drawn = 0

    # ---------------------------------------------------------------- helpers
    def _predict(self, runner, data_batch: dict, index: int):
        model = runner.model
        if is_model_wrapper(model):
            model = model.module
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
                raise IOError(
                    f'PaverVisualizationHook: could not write {path}')
        runner.visualizer.add_image(name, image, step=step)
        return path

    @staticmethod
    def _gt_of(sample, where: str) -> dict:
        """The picture's target fields of one data sample."""
        try:
            batch = stack_targets([sample], SAMPLE_FIELDS)
        except KeyError as err:
            raise KeyError(f'PaverVisualizationHook: the {where} data sample: '
                           f'{err.args[0]}') from err
        return {k: v[0] for k, v in batch.items()}

    # ------------------------------------------------------------------ hooks
    def before_run(self, runner) -> None:
        if self.bev_grid is None:
            model = runner.model
            if is_model_wrapper(model):
                model = model.module
            if getattr(model, 'bev_grid', None) is None:
                raise ValueError(
                    'PaverVisualizationHook: no bev_grid given and the model '
                    f'{type(model).__name__} has none')
            self.bev_grid = BEVGrid.build(model.bev_grid)

    def after_train_iter(self,
                         runner,
                         batch_idx: int,
                         data_batch: dict = None,
                         outputs: Optional[dict] = None) -> None:
        if not (self.interval and self.every_n_train_iters(
                runner, self.interval) and is_main_process() and data_batch):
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
        image = render_paver_sample(
            gt, pred, self.bev_grid, meta.get('lidar2ego'),
            f'train iter {step}  {meta.get("token", "")}', self.dpi)
        self._publish(runner, image, 'paver_train', step,
                      f'train_iter_{step:07d}.png')

    def before_val_epoch(self, runner) -> None:
        self._val_drawn = 0

    def before_test_epoch(self, runner) -> None:
        self._val_drawn = 0

    def _after_eval_iter(self, runner, batch_idx: int, outputs,
                         mode: str) -> None:
        if not (self.val_interval and batch_idx % self.val_interval == 0
                and self._val_drawn < self.max_val_images
                and is_main_process() and outputs):
            return
        index = min(self.sample_index, len(outputs) - 1)
        sample = outputs[index]
        gt = self._gt_of(sample, mode)
        pred = None
        if 'pred_paver' in sample:
            pred = {
                k: sample.pred_paver.get(k)
                for k in sample.pred_paver.keys()
            }
        step = runner.iter
        meta = sample.metainfo
        image = render_paver_sample(
            gt, pred, self.bev_grid, meta.get('lidar2ego'),
            f'{mode} batch {batch_idx} (train iter {step})'
            f'  {meta.get("token", "")}', self.dpi)
        self._publish(runner, image, f'paver_{mode}_batch{batch_idx}', step,
                      f'{mode}_iter_{step:07d}_batch_{batch_idx:05d}.png')
        self._val_drawn += 1

    def after_val_iter(self,
                       runner,
                       batch_idx: int,
                       data_batch: dict = None,
                       outputs: Optional[Sequence] = None) -> None:
        self._after_eval_iter(runner, batch_idx, outputs, 'val')

    def after_test_iter(self,
                        runner,
                        batch_idx: int,
                        data_batch: dict = None,
                        outputs: Optional[Sequence] = None) -> None:
        self._after_eval_iter(runner, batch_idx, outputs, 'test')
