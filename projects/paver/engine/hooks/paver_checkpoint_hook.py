"""mmengine's ``CheckpointHook`` that also keeps the initial state."""
import os.path as osp
from typing import Optional, Union

from mmengine.dist import is_main_process
from mmengine.hooks import CheckpointHook

from mmdet3d.registry import HOOKS
from .paver_random_state_hook import (get_random_state, is_resuming,
                                      set_random_state)

DATA_BATCH = Optional[Union[dict, tuple, list]]


@HOOKS.register_module()
class PaverCheckpointHook(CheckpointHook):
    """``CheckpointHook`` that also writes the state before the first
    training iteration.

    With ``save_initial`` a run that starts at iteration 0 writes the
    initialised (or ``load_from``-loaded) model, with its optimizer and
    scheduler state, as ``filename_tmpl.format(0)`` (``epoch_0.pth`` by
    epoch, ``iter_0.pth`` by iteration) right before iteration 1, after its
    first batch is loaded: the reference of the checkpoint-dynamics
    analysis (how far pretraining moved the weights). It is written like
    every checkpoint (``backend_args``, ``last_checkpoint``, the random
    state of ``PaverRandomStateHook``), so a resume from it continues like
    the uninterrupted run; it is not counted in ``max_keep_ckpts`` (never
    removed), and a run resumed from any checkpoint does not write it
    again. The random state is put back after the save, so the run draws,
    and logs, what it would without this checkpoint.

    Args:
        save_initial (bool): Write the initial checkpoint. Defaults to True.
        *args, **kwargs: As for ``CheckpointHook``.
    """

    def __init__(self, *args, save_initial: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.save_initial = save_initial
        self._resumed = False

    def after_load_checkpoint(self, runner, checkpoint: dict) -> None:
        self._resumed = is_resuming(runner)

    def before_train_iter(self,
                          runner,
                          batch_idx: int,
                          data_batch: DATA_BATCH = None) -> None:
        if not self.save_initial or self._resumed or runner.iter != 0:
            return
        filename = self.filename_tmpl.format(0)
        runner.logger.info(
            f'Saving the initial checkpoint {filename} (before iteration 1)')
        self.last_ckpt = self.file_backend.join_path(self.out_dir, filename)
        runner.message_hub.update_info('last_ckpt', self.last_ckpt)
        # Whatever the save draws is given back: iteration 1 draws what it
        # would draw without this checkpoint.
        state = get_random_state()
        try:
            runner.save_checkpoint(
                self.out_dir,
                filename,
                self.file_client_args,
                save_optimizer=self.save_optimizer,
                save_param_scheduler=self.save_param_scheduler,
                meta=dict(epoch=0, iter=0),
                by_epoch=self.by_epoch,
                backend_args=self.backend_args,
                **self.args)
        finally:
            set_random_state(state)
        if is_main_process():  # as CheckpointHook writes it
            with open(osp.join(runner.work_dir, 'last_checkpoint'), 'w') as f:
                f.write(self.last_ckpt)
