"""Runner checkpoints load through the allowlist, and nothing else does."""
import os
import pickle
from collections import OrderedDict

import numpy as np
import pytest
import torch
from mmengine.logging import MessageHub

from projects.paver.engine.runner_checkpoints import (allow_runner_checkpoints,
                                                      load_runner_checkpoint)


def _runner_like_checkpoint(path: str) -> None:
    """What mmengine's Runner saves: tensors, optimizer state, a message hub
    with HistoryBuffers, numpy values in the meta."""
    hub = MessageHub.get_instance('paver_test_checkpoint')
    for value in (0.5, 0.25, 0.125):
        hub.update_scalar('train/loss', value)
    hub.update_info('iter', 7)
    torch.save(dict(
        meta=dict(epoch=1, iter=7, seed=np.int64(3), time=np.float64(1.5),
                  dataset_meta=dict(classes=('car', ))),
        state_dict=OrderedDict(w=torch.arange(4.0), n=torch.tensor(2)),
        optimizer=dict(state={0: dict(exp_avg=torch.ones(4))},
                       param_groups=[dict(lr=1e-4, params=[0])]),
        message_hub=hub.state_dict()), path)


def test_reads_runner_checkpoint_that_weights_only_refuses(tmp_path):
    path = str(tmp_path / 'epoch_1.pth')
    _runner_like_checkpoint(path)
    # The trap: torch's default (weights_only=True) refuses mmengine's own file.
    with pytest.raises(pickle.UnpicklingError):
        torch.load(path, weights_only=True)
    ckpt = load_runner_checkpoint(path, 'cpu')
    assert torch.equal(ckpt['state_dict']['w'], torch.arange(4.0))
    assert ckpt['meta']['seed'] == 3 and ckpt['meta']['iter'] == 7
    buffer = ckpt['message_hub']['log_scalars']['train/loss']
    assert buffer.mean() == pytest.approx(0.875 / 3)
    assert buffer.current() == 0.125
    # Through mmengine, as resume / load_from / tools/test.py do.
    allow_runner_checkpoints()
    from mmengine.runner.checkpoint import _load_checkpoint
    assert torch.equal(_load_checkpoint(path, 'cpu')['optimizer']['state'][0]['exp_avg'],
                       torch.ones(4))


class _RunsCode:
    """A pickle that would run a command when loaded."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f'touch {self.marker}', ))


def test_refuses_code_and_foreign_getattr(tmp_path):
    marker = tmp_path / 'ran'
    torch.save(dict(x=_RunsCode(str(marker))), tmp_path / 'evil.pth')
    with pytest.raises(pickle.UnpicklingError, match='system is not among'):
        load_runner_checkpoint(str(tmp_path / 'evil.pth'))
    assert not marker.exists()

    class _Getattr:
        def __reduce__(self):
            return (getattr, ('a string', 'upper'))

    torch.save(dict(x=_Getattr()), tmp_path / 'getattr.pth')
    with pytest.raises(pickle.UnpicklingError, match='only HistoryBuffer'):
        load_runner_checkpoint(str(tmp_path / 'getattr.pth'))


def test_missing_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match='nope.pth'):
        load_runner_checkpoint(str(tmp_path / 'nope.pth'))
