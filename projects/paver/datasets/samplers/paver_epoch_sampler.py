"""A sampler that tells the dataset its epoch and can start mid-epoch."""
from typing import Iterator, Sized, Tuple

from mmengine.dataset import DefaultSampler

from mmdet3d.registry import DATA_SAMPLERS


def split_epoch_index(index: int, dataset_len: int) -> Tuple[int, int]:
    """``(epoch, sample index)`` of an index from :class:`PaverEpochSampler`
    (plain indices below ``dataset_len`` are epoch 0)."""
    if index < 0 or dataset_len <= 0:
        raise IndexError(f'index {index} out of range for a dataset of '
                         f'{dataset_len} samples')
    return divmod(int(index), int(dataset_len))


@DATA_SAMPLERS.register_module()
class PaverEpochSampler(DefaultSampler):
    """mmengine's ``DefaultSampler`` with two additions for long runs.

    - **The epoch travels with the index.** It yields ``epoch *
      len(dataset) + i`` for sample ``i``; the PAVER datasets split it back
      (:func:`split_epoch_index`) and put ``epoch`` into the sample, so a
      transform's randomness can depend on (seed, token, epoch) alone:
      state that survives a resume, unlike anything a worker process keeps.
      The shuffled order itself is ``DefaultSampler``'s (``seed + epoch``).
    - **Mid-epoch start.** :meth:`start_at` skips the first samples of this
      rank's order for the next pass, so a run resumed from an iteration
      checkpoint continues with the samples the interrupted epoch had not
      yet seen (``PaverEpochBasedTrainLoop`` calls it).

    Args:
        dataset (Sized): A dataset that accepts epoch-encoded indices
            (``PaverNuScenesDataset``, ``PaverB2DDataset``).
        shuffle (bool): Shuffle each epoch.
        seed (int, optional): Shuffle seed (synchronised across ranks when
            None).
        round_up (bool): Pad to a multiple of the world size.
    """

    def __init__(self,
                 dataset: Sized,
                 shuffle: bool = True,
                 seed: int = None,
                 round_up: bool = True) -> None:
        super().__init__(
            dataset, shuffle=shuffle, seed=seed, round_up=round_up)
        self._start = 0

    def start_at(self, num_samples: int) -> None:
        """Skip the first ``num_samples`` of this rank's order (0: none)."""
        if not 0 <= num_samples <= self.num_samples:
            raise ValueError(f'PaverEpochSampler.start_at: {num_samples} is '
                             f'outside [0, {self.num_samples}] samples of '
                             'this rank')
        self._start = int(num_samples)

    def __iter__(self) -> Iterator[int]:
        offset = self.epoch * len(self.dataset)
        indices = list(super().__iter__())[self._start:]
        return iter([offset + i for i in indices])

    def __len__(self) -> int:
        return self.num_samples - self._start
