"""PaverAtomicLocalBackend: checkpoints are replaced whole or not at all,
with the mode of a file the user writes."""
import os

import pytest
import torch
from mmengine.fileio import get_file_backend
from mmengine.runner.checkpoint import save_checkpoint

import projects.paver.engine  # noqa: F401  (registers the backend)
from projects.paver.engine import atomic_local_backend as module

BACKEND_ARGS = dict(backend='paver_atomic_local')


def test_save_checkpoint_goes_through_the_atomic_backend(tmp_path):
    backend = get_file_backend(str(tmp_path), backend_args=BACKEND_ARGS)
    assert isinstance(backend, module.PaverAtomicLocalBackend)
    path = str(tmp_path / 'sub' / 'iter_2.pth')
    save_checkpoint({'state_dict': {
        'w': torch.arange(3.)
    }},
                    path,
                    backend_args=BACKEND_ARGS)
    assert torch.equal(torch.load(path)['state_dict']['w'], torch.arange(3.))
    backend.put_text('iter_2.pth', str(tmp_path / 'last_checkpoint'))
    assert (tmp_path / 'last_checkpoint').read_text() == 'iter_2.pth'
    assert os.listdir(tmp_path / 'sub') == ['iter_2.pth']  # no temp left


@pytest.mark.parametrize('umask', (0o022, 0o002))
def test_checkpoints_have_the_mode_of_a_plain_file(tmp_path, umask):
    backend = get_file_backend(str(tmp_path), backend_args=BACKEND_ARGS)
    old = os.umask(umask)
    try:
        save_checkpoint({'state_dict': {
            'w': torch.ones(2)
        }},
                        str(tmp_path / 'epoch_1.pth'),
                        backend_args=BACKEND_ARGS)
        backend.put(b'x', str(tmp_path / 'iter_3.pth'))
        backend.put_text('epoch_1.pth', str(tmp_path / 'last_checkpoint'))
        with open(tmp_path / 'plain', 'wb') as f:
            f.write(b'x')
    finally:
        os.umask(old)
    want = os.stat(tmp_path / 'plain').st_mode
    assert want & 0o777 == 0o666 & ~umask
    for name in ('epoch_1.pth', 'iter_3.pth', 'last_checkpoint'):
        assert os.stat(tmp_path / name).st_mode == want, name


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / 'iter_1.pth'
    path.write_bytes(b'old complete checkpoint')

    def killed(src, dst):  # the process dies before the rename
        raise KeyboardInterrupt

    monkeypatch.setattr(os, 'replace', killed)
    with pytest.raises(KeyboardInterrupt):
        module.PaverAtomicLocalBackend().put(b'new' * 1000, str(path))
    assert path.read_bytes() == b'old complete checkpoint'
    assert os.listdir(tmp_path) == ['iter_1.pth']  # temp file cleaned up


def test_runtime_config_selects_it():
    from mmengine.config import Config

    from tests.conftest import PROJECT_ROOT
    cfg = Config.fromfile(
        os.path.join(PROJECT_ROOT, 'configs', 'paver', '_base_',
                     'default_runtime.py'))
    assert cfg.default_hooks.checkpoint.backend_args == BACKEND_ARGS
