"""Checkpoint I/O: Runner checkpoints load through the allowlist and
nothing else does; what a file is; any file's encoder in PAVER's names;
digests; the strict fit check for evaluation; the atomic write and its
file mode."""
import os
import os.path as osp
import pickle
from collections import OrderedDict

import numpy as np
import pytest
import torch
from mmengine.logging import MessageHub
from torch import nn

from projects.paver.transfer import (EXPORT_FORMAT, TARGETS, atomic_write,
                                     check_checkpoint_fits, checkpoint_kind,
                                     export_encoder, load_runner_checkpoint,
                                     read_checkpoint, read_encoder_state_dict,
                                     tensor_sha256, write_export)
from projects.paver.transfer.checkpoint_io import (CheckpointMismatchError,
                                                   allow_runner_checkpoints)
from projects.paver.transfer.export import CheckpointWriteError
from tests.test_transfer._checkpoints import (encoder_state_dict,
                                              paver_checkpoint)

UMASKS = (0o022, 0o002)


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


def test_engine_name_makes_mmengine_read_local_files_with_the_allowlist():
    """tools and the analysis import it from projects.paver.engine."""
    from mmengine.runner.checkpoint import CheckpointLoader

    from projects.paver.engine import allow_runner_checkpoints as from_engine
    from_engine()
    loader = CheckpointLoader._get_checkpoint_loader('/work_dir/epoch_1.pth')
    assert loader is load_runner_checkpoint
    # Other schemes keep mmengine's own loaders.
    assert CheckpointLoader._get_checkpoint_loader(
        'https://x/y.pth') is not load_runner_checkpoint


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


def _plain_mode(folder) -> int:
    """st_mode of a file written with a plain open(path, 'wb')."""
    path = osp.join(folder, 'plain.bin')
    with open(path, 'wb') as f:
        f.write(b'x')
    mode = os.stat(path).st_mode
    os.remove(path)
    return mode


@pytest.mark.parametrize('umask', UMASKS)
def test_export_has_the_mode_of_a_plain_file(tmp_path, umask):
    obj = dict(state_dict=dict(a=torch.ones(3)), meta=dict(x=1))
    out = str(tmp_path / 'sub' / 'out.pth')
    old = os.umask(umask)
    try:
        assert write_export(obj, out) == 1
        want = _plain_mode(osp.dirname(out))
    finally:
        os.umask(old)
    assert os.stat(out).st_mode == want
    assert want & 0o777 == 0o666 & ~umask
    back = torch.load(out, weights_only=True)
    assert torch.equal(back['state_dict']['a'], obj['state_dict']['a'])
    assert sorted(os.listdir(osp.dirname(out))) == ['out.pth']


def test_atomic_write_keeps_the_old_file_when_verify_refuses(tmp_path):
    path = tmp_path / 'f.bin'
    path.write_bytes(b'old')

    def refuse(tmp):
        assert open(tmp, 'rb').read() == b'new'
        raise ValueError('no')

    with pytest.raises(ValueError, match='no'):
        atomic_write(str(path), lambda f: f.write(b'new'), refuse)
    assert path.read_bytes() == b'old' and os.listdir(tmp_path) == ['f.bin']
    assert atomic_write(
        str(path), lambda f: f.write(b'new'),
        lambda tmp: os.path.getsize(tmp)) == 3
    assert path.read_bytes() == b'new'


def test_write_export_refuses_a_file_that_reads_back_different(
        tmp_path, monkeypatch):
    real_save = torch.save

    def meta_changing_save(obj, f, *args, **kwargs):
        real_save(dict(state_dict=obj['state_dict'], meta=dict(x=2)), f)

    monkeypatch.setattr(torch, 'save', meta_changing_save)
    out = str(tmp_path / 'out.pth')
    with pytest.raises(CheckpointWriteError, match='re-read meta differs'):
        write_export(
            dict(state_dict=dict(a=torch.ones(1)), meta=dict(x=1)), out)
    assert os.listdir(tmp_path) == []


def test_truncated_runner_checkpoint_names_the_file(tmp_path):
    from mmengine.runner.checkpoint import CheckpointLoader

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


@pytest.mark.parametrize('target', ['vad-tiny', 'uniad-tiny-b2d'])
def test_encoder_state_dict_of_a_runner_checkpoint_export_and_vad_file(
        target, tmp_path):
    sd = encoder_state_dict(target, seed=2)
    runner = str(tmp_path / 'epoch_1.pth')
    torch.save(paver_checkpoint(sd), runner)  # module. prefix, PAVER head
    export = str(tmp_path / 'export.pth')
    export_encoder(runner, export, target, quiet=True)
    vad = str(tmp_path / 'vad_finetuned.pth')
    head = {
        'pts_bbox_head.transformer.decoder.layers.0.norms.0.weight':
        torch.ones(256),
        'pts_bbox_head.cls_branches.0.0.bias':
        torch.zeros(10)
    }
    torch.save(dict(state_dict=dict(sd, **head), meta={}), vad)
    for path in (runner, export, vad):
        got = read_encoder_state_dict(path)
        assert list(got) == list(sd) == list(TARGETS[target].expected_keys())
        assert all(torch.equal(got[k], sd[k]) for k in sd), path


def test_encoder_state_dict_of_an_export_with_renamed_keys(
        tmp_path, monkeypatch):
    """A target whose checkpoint names differ is read back in PAVER's."""
    import dataclasses
    renamed = dataclasses.replace(
        TARGETS['vad-tiny'], revise_keys=((r'^img_backbone\.', 'bb.'), ))
    monkeypatch.setitem(TARGETS, 'vad-tiny', renamed)
    src = str(tmp_path / 'src.pth')
    sd = encoder_state_dict('vad-tiny')
    torch.save(paver_checkpoint(sd), src)
    out = str(tmp_path / 'out.pth')
    export_encoder(src, out, 'vad-tiny', quiet=True)
    written = torch.load(out, weights_only=True)['state_dict']
    assert 'bb.conv1.weight' in written
    assert 'img_backbone.conv1.weight' not in written
    assert list(read_encoder_state_dict(out)) == list(sd)


class _Model(nn.Module):
    """Names like PAVER's: an encoder part and a PAVER head."""

    def __init__(self, bev: int = 100) -> None:
        super().__init__()
        self.pts_bbox_head = nn.Module()
        self.pts_bbox_head.bev_embedding = nn.Embedding(bev, 4)
        self.paver_head = nn.Linear(4, 2)


def _save(tmp_path, state_dict, name='ckpt.pth', **extra):
    path = str(tmp_path / name)
    torch.save(dict(state_dict=state_dict, **extra), path)
    return path


def test_matching_checkpoint_fits(tmp_path):
    model = _Model()
    path = _save(tmp_path, model.state_dict())
    assert check_checkpoint_fits(model, path) == dict(num_tensors=3)


def test_other_size_is_refused_with_the_mismatched_keys(tmp_path):
    path = _save(tmp_path, _Model(bev=400).state_dict())
    with pytest.raises(CheckpointMismatchError) as err:
        check_checkpoint_fits(_Model(bev=100), path, 'tiny.py')
    msg = str(err.value)
    assert path in msg and 'with tiny.py' in msg
    assert '1 mismatched key(s)' in msg
    assert 'pts_bbox_head.bev_embedding.weight' in msg
    assert '[400, 4]' in msg and '[100, 4]' in msg


def test_encoder_export_is_refused_as_having_no_head(tmp_path):
    sd = {
        k: v
        for k, v in _Model().state_dict().items()
        if not k.startswith('paver_head')
    }
    path = _save(tmp_path, sd, meta=dict(format=EXPORT_FORMAT))
    with pytest.raises(CheckpointMismatchError) as err:
        check_checkpoint_fits(_Model(), path)
    msg = str(err.value)
    assert 'encoder export' in msg and '2 missing key(s)' in msg
    assert 'paver_head.weight' in msg


def test_nan_weights_are_refused(tmp_path):
    sd = _Model().state_dict()
    sd['paver_head.bias'][0] = float('nan')
    with pytest.raises(CheckpointMismatchError, match='paver_head.bias'):
        check_checkpoint_fits(_Model(), _save(tmp_path, sd))
