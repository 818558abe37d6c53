"""An epoch-based training loop that resumes mid-epoch where it stopped."""
from mmengine.runner import EpochBasedTrainLoop

from mmdet3d.registry import LOOPS


@LOOPS.register_module()
class PaverEpochBasedTrainLoop(EpochBasedTrainLoop):
    """``EpochBasedTrainLoop`` that continues an interrupted epoch.

    mmengine restores ``epoch`` and ``iter`` from an iteration checkpoint but
    restarts the epoch at batch 0: a run killed after 6 of 10 iterations and
    resumed from ``iter_6.pth`` runs 10 more, two of them past the
    schedule's end, and its first batch is not the one the uninterrupted run
    would have seen next. Here the epoch goes on from batch ``iter - epoch *
    iters_per_epoch``: the sampler (:class:`PaverEpochSampler`) skips the
    samples already seen, so the resumed run sees exactly the batches, and
    ends at exactly the iteration, of the uninterrupted one.

    Args: as ``EpochBasedTrainLoop``; the dataloader's sampler must be a
    ``PaverEpochSampler`` (checked when an epoch has to be continued).
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._iters_per_epoch = len(self.dataloader)

    def run_epoch(self) -> None:
        """Iterate the rest of the current epoch (all of it unless resumed
        from the middle)."""
        done = self._iter - self._epoch * self._iters_per_epoch
        if done <= 0:
            return super().run_epoch()
        sampler = self.dataloader.sampler
        batch_size = self.dataloader.batch_size
        if not hasattr(sampler, 'start_at') or batch_size is None:
            raise TypeError(
                'PaverEpochBasedTrainLoop: resuming at batch '
                f'{done} of epoch {self._epoch + 1} needs '
                "train_dataloader.sampler=dict(type='PaverEpochSampler') "
                'and a plain batch_size; got '
                f'{type(sampler).__name__} with batch_size={batch_size}')
        sampler.start_at(done * batch_size)
        try:
            self.runner.call_hook('before_train_epoch')
            self.runner.model.train()
            for idx, data_batch in enumerate(self.dataloader, start=done):
                self.run_iter(idx, data_batch)
        finally:
            sampler.start_at(0)
        self.runner.call_hook('after_train_epoch')
        self._epoch += 1
