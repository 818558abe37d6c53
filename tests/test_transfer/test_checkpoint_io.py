"""Checkpoint I/O: Runner checkpoints load through the allowlist and
nothing else does; what a file is; digests; the atomic, verified write."""
import os
import os.path as osp
import pickle
from collections import OrderedDict

import numpy as np
import pytest
import torch
from mmengine.logging import MessageHub

from projects.paver.transfer import (CheckpointWriteError,
                                     allow_runner_checkpoints, checkpoint_kind,
                                     load_runner_checkpoint, read_checkpoint,
                                     tensor_sha256, write_atomic)


def _runner_like_checkpoint(path: str) -> None:
    """What mmengine's Runner saves: tensors, optimizer state, a message hub
    with HistoryBuffers, numpy values in the meta."""
    hub = MessageHub.get_instance('paver_test_checkpoint')
    for value in (0.5, 0.25, 0.125):
        hub.update_scalar('train/loss', value)
    hub.update_info('iter', 7)
    torch.save(
        dict(
            meta=dict(
                epoch=1,
                iter=7,
                seed=np.int64(3),
                time=np.float64(1.5),
                dataset_meta=dict(classes=('car', ))),
            state_dict=OrderedDict(w=torch.arange(4.0), n=torch.tensor(2)),
            optimizer=dict(
                state={0: dict(exp_avg=torch.ones(4))},
                param_groups=[dict(lr=1e-4, params=[0])]),
            message_hub=hub.state_dict()), path)


def test_reads_runner_checkpoint_that_weights_only_refuses(tmp_path):
    path = str(tmp_path / 'epoch_1.pth')
    _runner_like_checkpoint(path)
    # The trap: torch's default (weights_only=True) refuses mmengine's own
    # file.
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
    loaded = _load_checkpoint(path, 'cpu')
    assert torch.equal(loaded['optimizer']['state'][0]['exp_avg'],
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


def test_engine_still_exports_the_loader():
    """tools and the analysis runner import it from projects.paver.engine
    too; both names are one function."""
    from projects.paver.engine import allow_runner_checkpoints as from_engine
    assert from_engine is allow_runner_checkpoints


def test_read_checkpoint_layouts_and_refusals(tmp_path):
    runner = str(tmp_path / 'epoch_1.pth')
    _runner_like_checkpoint(runner)
    ckpt, sd = read_checkpoint(runner)
    assert list(sd) == ['w', 'n'] and 'message_hub' in ckpt
    # DDP prefixes go; a bare state dict is its own state dict.
    bare = str(tmp_path / 'bare.pth')
    torch.save(OrderedDict([('module.a.b', torch.ones(2))]), bare)
    assert list(read_checkpoint(bare)[1]) == ['a.b']
    model_key = str(tmp_path / 'model_key.pth')
    torch.save(dict(model=dict(x=torch.zeros(1))), model_key)
    assert list(read_checkpoint(model_key)[1]) == ['x']
    no_sd = str(tmp_path / 'no_sd.pth')
    torch.save(dict(hello=1, world=2), no_sd)
    with pytest.raises(ValueError, match=r"no state_dict .*\['hello'"):
        read_checkpoint(no_sd)
    assert read_checkpoint(no_sd, require_state_dict=False)[1] == {}
    not_tensor = str(tmp_path / 'not_tensor.pth')
    torch.save(dict(state_dict=dict(a=torch.ones(1), b=3)), not_tensor)
    with pytest.raises(ValueError, match=r"not tensors: \['b'\]"):
        read_checkpoint(not_tensor)
    a_list = str(tmp_path / 'list.pth')
    torch.save([torch.ones(1)], a_list)
    with pytest.raises(ValueError, match='expected a dict checkpoint'):
        read_checkpoint(a_list)
    with pytest.raises(FileNotFoundError, match='nope.pth'):
        read_checkpoint(str(tmp_path / 'nope.pth'))


def test_checkpoint_kind():
    enc = {'img_backbone.conv1.weight': torch.ones(1)}
    head = {'paver_head.mask_token': torch.ones(1)}
    assert checkpoint_kind({}, {**enc, **head}) == 'paver'
    assert checkpoint_kind({}, enc) == 'encoder'
    assert checkpoint_kind({}, head) == 'none'
    export = dict(meta=dict(format='paver-encoder-export'))
    assert checkpoint_kind(export, enc) == 'export'


def test_tensor_sha256_sees_dtype_shape_and_every_bit():
    t = torch.arange(6, dtype=torch.float32)
    base = tensor_sha256(t)
    assert base == tensor_sha256(t.clone())
    # A strided view digests as its values, not its storage.
    assert tensor_sha256(torch.stack([t, -t], 1)[:, 0]) == base
    assert tensor_sha256(t.view(2, 3)) != base
    assert tensor_sha256(t.double()) != base
    bumped = t.clone()
    bumped[5] = torch.nextafter(bumped[5], torch.tensor(10.))
    assert tensor_sha256(bumped) != base
    assert len(tensor_sha256(torch.tensor(3))) == 64  # 0-d tensors work


def test_write_atomic_round_trip_and_mode(tmp_path):
    obj = dict(state_dict=dict(a=torch.ones(3)), meta=dict(x=1))
    out = str(tmp_path / 'sub' / 'out.pth')
    assert write_atomic(obj, out) == 1
    back = torch.load(out, weights_only=True)
    assert torch.equal(back['state_dict']['a'], obj['state_dict']['a'])
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(out).st_mode & 0o777 == 0o666 & ~umask
    assert sorted(os.listdir(osp.dirname(out))) == ['out.pth']


def test_write_atomic_refuses_a_file_that_reads_back_different(
        tmp_path, monkeypatch):
    real_save = torch.save

    def meta_changing_save(obj, f, *args, **kwargs):
        real_save(dict(state_dict=obj['state_dict'], meta=dict(x=2)), f)

    monkeypatch.setattr(torch, 'save', meta_changing_save)
    out = str(tmp_path / 'out.pth')
    with pytest.raises(CheckpointWriteError, match='re-read meta differs'):
        write_atomic(
            dict(state_dict=dict(a=torch.ones(1)), meta=dict(x=1)), out)
    assert os.listdir(tmp_path) == []


def test_truncated_runner_checkpoint_names_the_file(tmp_path):
    from mmengine.runner.checkpoint import CheckpointLoader

    from projects.paver.transfer import allow_runner_checkpoints
    good = tmp_path / 'iter_1.pth'
    torch.save(dict(state_dict=dict(w=torch.zeros(1000))), str(good))
    cut = tmp_path / 'iter_2.pth'
    cut.write_bytes(good.read_bytes()[:2000])  # killed while saving
    allow_runner_checkpoints()
    with pytest.raises(RuntimeError) as err:
        CheckpointLoader.load_checkpoint(str(cut), map_location='cpu')
    msg = str(err.value)
    assert str(cut) in msg and '2000 bytes' in msg
    assert 'truncated' in msg and 'iter_1.pth' in msg
