"""PaverCheckpointHook: the initial checkpoint, when it is written and what
it leaves behind.

Resuming from it is checked on the demo run in
tests/test_tools/test_train_test.py."""
import random
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from mmengine.logging import MessageHub

from projects.paver.engine.hooks import PaverCheckpointHook
from projects.paver.engine.hooks.paver_random_state_hook import (
    get_random_state, same_random_state)


class _Runner(SimpleNamespace):
    """What the hook uses of a Runner; ``save_checkpoint`` records its
    arguments and draws from every generator, as a careless save could."""

    def __init__(self, work_dir, it: int = 0, resume: bool = False) -> None:
        super().__init__(
            work_dir=str(work_dir),
            iter=it,
            epoch=0,
            _resume=resume,
            saved=[],
            logger=SimpleNamespace(info=lambda msg: None),
            message_hub=MessageHub(f'paver_ckpt_hook_test_{id(self)}'))

    def save_checkpoint(self, out_dir, filename, *args, **kwargs) -> None:
        random.random(), np.random.rand(), torch.rand(1)
        self.saved.append((out_dir, filename, kwargs))


def _hook(runner, **kwargs) -> PaverCheckpointHook:
    hook = PaverCheckpointHook(interval=1, max_keep_ckpts=1, **kwargs)
    hook.before_train(runner)
    return hook


@pytest.mark.parametrize('by_epoch, name', [(True, 'epoch_0.pth'),
                                            (False, 'iter_0.pth')])
def test_initial_checkpoint_before_iteration_1(tmp_path, by_epoch, name):
    runner = _Runner(tmp_path)
    hook = _hook(runner, by_epoch=by_epoch)
    torch.manual_seed(3)
    state = get_random_state()
    hook.before_train_iter(runner, 0)
    (out_dir, filename, kwargs), = runner.saved
    assert (out_dir, filename) == (str(tmp_path), name)
    assert kwargs['meta'] == dict(epoch=0, iter=0)
    assert kwargs['by_epoch'] is by_epoch and kwargs['save_optimizer']
    # The save's draws are given back.
    assert same_random_state(get_random_state(), state)
    assert (tmp_path / 'last_checkpoint').read_text() == str(tmp_path / name)
    assert runner.message_hub.get_info('last_ckpt') == str(tmp_path / name)
    # Not one of the max_keep_ckpts that later saves remove.
    assert list(hook.keep_ckpt_ids) == []
    runner.iter = 1
    hook.before_train_iter(runner, 1)
    assert len(runner.saved) == 1


def test_no_initial_checkpoint_when_off_resumed_or_later(tmp_path):
    runner = _Runner(tmp_path)
    _hook(runner, save_initial=False).before_train_iter(runner, 0)
    later = _Runner(tmp_path, it=4)
    _hook(later).before_train_iter(later, 0)
    # A resume from an initial checkpoint starts at iteration 0 again.
    resumed = _Runner(tmp_path, resume=True)
    hook = _hook(resumed)
    hook.after_load_checkpoint(resumed, dict(meta=dict(epoch=0, iter=0)))
    hook.before_train_iter(resumed, 0)
    assert runner.saved == later.saved == resumed.saved == []
    assert not (tmp_path / 'last_checkpoint').exists()
    # load_from (weights only) starts a new run: it has its initial state.
    loaded = _Runner(tmp_path)
    hook = _hook(loaded)
    hook.after_load_checkpoint(loaded, dict(meta=dict(epoch=3, iter=30)))
    hook.before_train_iter(loaded, 0)
    assert [f for _, f, _ in loaded.saved] == ['epoch_0.pth']
