"""The random state of training, kept in every checkpoint and restored on
resume, so that a resumed run draws what the uninterrupted run drew."""
import random
from typing import List, Optional, Sequence, Union

import numpy as np
import torch
from mmengine.dist import all_gather_object, get_rank, get_world_size
from mmengine.hooks import Hook

from mmdet3d.registry import HOOKS

DATA_BATCH = Optional[Union[dict, tuple, list]]

#: Checkpoint entry (beside ``meta`` and ``state_dict``) that holds the
#: state: ``dict(per_rank=bool, states=[state, ...])``, one state when every
#: rank draws the same numbers, else one per rank in rank order.
RANDOM_STATE_KEY = 'random_state'


def is_resuming(runner) -> bool:
    """Whether ``runner`` resumes a run (``resume=True``) rather than
    loading weights only (``load_from``, a new run); mmengine keeps this
    flag private."""
    return bool(getattr(runner, '_resume', False))


def _cuda_device_count() -> int:
    return torch.cuda.device_count() if torch.cuda.is_available() else 0


def get_random_state() -> dict:
    """This process's generators: Python's ``random``, numpy's global one,
    torch's CPU one and, once CUDA is in use, every CUDA device's.

    Returns:
        dict: ``python`` (tuple), ``numpy`` (dict of builtins), ``torch``
        (uint8 CPU tensor) and ``cuda`` (list of uint8 CPU tensors, empty
        without CUDA); builtins and tensors only, so a weights-only
        ``torch.load`` reads them.
    """
    np_state = np.random.get_state(legacy=False)
    cuda = []
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        cuda = list(torch.cuda.get_rng_state_all())
    return dict(
        python=random.getstate(),
        numpy=dict(
            bit_generator=np_state['bit_generator'],
            key=np_state['state']['key'].tolist(),
            pos=int(np_state['state']['pos']),
            has_gauss=int(np_state['has_gauss']),
            gauss=float(np_state['gauss'])),
        torch=torch.get_rng_state(),
        cuda=cuda)


def set_random_state(state: dict) -> None:
    """Put the generators into ``state`` (from :func:`get_random_state`; its
    tensors may lie on any device).

    Raises:
        ValueError: when ``state`` holds CUDA states for another number of
            devices than this process sees.
    """
    version, internal, gauss = state['python']
    random.setstate((version, tuple(internal), gauss))
    np_state = state['numpy']
    np.random.set_state(
        dict(
            bit_generator=np_state['bit_generator'],
            state=dict(
                key=np.asarray(np_state['key'], dtype=np.uint32),
                pos=np_state['pos']),
            has_gauss=np_state['has_gauss'],
            gauss=np_state['gauss']))
    torch.set_rng_state(state['torch'].cpu())
    cuda = state.get('cuda') or []
    if cuda:
        count = _cuda_device_count()
        if len(cuda) != count:
            raise ValueError(
                f'the random state holds {len(cuda)} CUDA generators, this '
                f'process sees {count} CUDA devices')
        torch.cuda.set_rng_state_all([s.cpu() for s in cuda])


def same_random_state(a: dict, b: dict) -> bool:
    """Whether two :func:`get_random_state` results are equal."""
    return (a['python'] == b['python'] and a['numpy'] == b['numpy']
            and torch.equal(a['torch'], b['torch'])
            and len(a['cuda']) == len(b['cuda'])
            and all(torch.equal(x, y) for x, y in zip(a['cuda'], b['cuda'])))


@HOOKS.register_module()
class PaverRandomStateHook(Hook):
    """Keeps the random state in every checkpoint and restores it on resume.

    The generators (see :func:`get_random_state`) are pinned at iteration
    boundaries: the state after each training iteration is captured and put
    back right before the next one, so draws made between two iterations
    (a new epoch's ``DataLoader`` iterator, a validation, a checkpoint, a
    picture) do not shift the training's random stream. A checkpoint stores
    the pinned state; ``runner.resume`` loads it and the first training
    iteration after the resume starts from it, after the Runner's re-seeding
    and the new ``DataLoader`` iterator's draw. So a resumed run draws, in
    every training iteration, what the uninterrupted run drew there
    (dropout masks included). Draws of data workers do not pass through
    here; the pipeline keys its own (the action noise) on seed, sample and
    epoch.

    With several processes whose generators agree (mmengine's
    ``randomness.diff_rank_seed=False``: every rank draws the same numbers),
    rank 0's state serves all ranks and any number of them. When they
    differ (``diff_rank_seed=True``) every rank's state is gathered into the
    checkpoint and a resume restores it only with the same number of
    processes (with another number it says so in the log and keeps the
    Runner's re-seeded generators).

    A checkpoint without the state (written without this hook) resumes
    with the re-seeded generators, with a warning.
    """

    priority = 'VERY_HIGH'  # first before an iteration, first after it

    def __init__(self) -> None:
        self._pinned: Optional[dict] = None  # this rank's state
        self._saved: Optional[dict] = None  # what a checkpoint stores
        self._per_rank: Optional[bool] = None

    def _capture(self, runner) -> None:
        state = get_random_state()
        self._pinned = state
        if get_world_size() == 1:
            self._per_rank = False
        elif self._per_rank is None or self._per_rank:
            states: List[dict] = all_gather_object(state)
            if self._per_rank is None:
                self._per_rank = not all(
                    same_random_state(s, states[0]) for s in states[1:])
                if self._per_rank:
                    runner.logger.info(
                        'PaverRandomStateHook: the ranks draw different '
                        'random numbers (randomness.diff_rank_seed=True); '
                        'checkpoints keep every rank\'s random state, and a '
                        'resume restores it only with the same number of '
                        f'processes ({len(states)})')
            if self._per_rank:
                self._saved = dict(per_rank=True, states=states)
                return
        self._saved = dict(per_rank=False, states=[state])

    def before_train_iter(self,
                          runner,
                          batch_idx: int,
                          data_batch: DATA_BATCH = None) -> None:
        if self._pinned is None:
            self._capture(runner)
        else:
            set_random_state(self._pinned)

    def after_train_iter(self,
                         runner,
                         batch_idx: int,
                         data_batch: DATA_BATCH = None,
                         outputs: Optional[dict] = None) -> None:
        self._capture(runner)

    def before_save_checkpoint(self, runner, checkpoint: dict) -> None:
        saved = self._saved
        if saved is None:  # a save before any training iteration
            saved = dict(per_rank=False, states=[get_random_state()])
        checkpoint[RANDOM_STATE_KEY] = saved

    def after_load_checkpoint(self, runner, checkpoint: dict) -> None:
        if not is_resuming(runner):
            return
        saved = checkpoint.get(RANDOM_STATE_KEY)
        if saved is None:
            runner.logger.warning(
                'PaverRandomStateHook: the checkpoint holds no random state; '
                'the resumed run draws from the re-seeded generators, not '
                'what the uninterrupted run would have drawn')
            return
        states: Sequence[dict] = saved['states']
        if not saved['per_rank']:
            state, self._per_rank = states[0], False
        elif len(states) == get_world_size():
            state, self._per_rank = states[get_rank()], True
        else:
            runner.logger.warning(
                'PaverRandomStateHook: the checkpoint holds the random state '
                f'of {len(states)} processes with different draws '
                f'(diff_rank_seed=True), this run has {get_world_size()}; '
                'not restored: the resumed run draws from the re-seeded '
                'generators')
            return
        count = _cuda_device_count()
        if state['cuda'] and len(state['cuda']) != count:
            runner.logger.warning(
                'PaverRandomStateHook: the checkpoint holds the random state '
                f"of {len(state['cuda'])} CUDA devices, this process sees "
                f'{count}; the CUDA generators keep their re-seeded state')
            state = dict(state, cuda=[])
        self._pinned = state
        runner.logger.info(
            'PaverRandomStateHook: random state restored from the '
            'checkpoint; it takes effect at the next training iteration')
