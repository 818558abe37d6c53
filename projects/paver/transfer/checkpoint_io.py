"""Reading and writing checkpoints: Runner checkpoints under torch >= 2.6,
what a file is, and the atomic, re-read-verified write of an export.

mmengine 0.10.7 calls ``torch.load`` without ``weights_only`` (resume,
``load_from``, ``tools/test.py``, ``load_checkpoint``). Since torch 2.6 that
means ``weights_only=True``, which refuses what mmengine itself pickles into
every checkpoint: the message hub's ``HistoryBuffer`` (whose statistics are
bound methods, pickled through ``getattr``) and numpy arrays and scalars. So
out of the box a checkpoint of this very training can be neither resumed nor
tested.

Turning the safety off (``weights_only=False`` or
``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD``) would let a checkpoint run any code.
:func:`load_runner_checkpoint` instead unpickles with an explicit allowlist
of exactly the globals mmengine writes, and resolves ``getattr`` only to a
HistoryBuffer's own statistics methods. Anything else is refused with its
name.

torch only at import time; mmengine is imported when a Runner checkpoint is
actually read.
"""
import hashlib
import os
import os.path as osp
import pickle
import tempfile
import types
from collections import OrderedDict
from typing import Any, Mapping, Optional, Tuple

import torch

from .key_schema import PAVER_HEAD_PREFIX, is_transferable, strip_module_prefix

#: ``meta['format']`` of a file written by :func:`.export.export_encoder`.
EXPORT_FORMAT = 'paver-encoder-export'
EXPORT_FORMAT_VERSION = 1

# (module, name) pairs as they appear in mmengine Runner checkpoints
# (measured on this project's checkpoints: state dict, optimizer, param
# schedulers, message hub, meta), plus numpy 2's module names.
ALLOWED_GLOBALS = frozenset({
    ('collections', 'OrderedDict'),
    ('torch._utils', '_rebuild_tensor_v2'),
    ('torch._utils', '_rebuild_parameter'),
    ('torch', 'Size'),
    ('mmengine.logging.history_buffer', 'HistoryBuffer'),
    ('numpy', 'ndarray'),
    ('numpy', 'dtype'),
    ('numpy.core.multiarray', '_reconstruct'),
    ('numpy.core.multiarray', 'scalar'),
    ('numpy._core.multiarray', '_reconstruct'),
    ('numpy._core.multiarray', 'scalar'),
    ('_codecs', 'encode'),  # how numpy pickles raw bytes under protocol 2
})


class CheckpointWriteError(ValueError):
    """A written file does not read back as what was saved."""


def _history_buffer_method(obj: Any, name: str) -> Any:
    """``getattr`` as HistoryBuffer's pickled state needs it, and no more."""
    from mmengine.logging.history_buffer import HistoryBuffer

    # HistoryBuffer pickles its statistics table as getattr(HistoryBuffer,
    # 'min'), getattr(HistoryBuffer, 'max'), ...
    # Its table is filled lazily, so the four built-ins are listed here.
    methods = {
        'min', 'max', 'current', 'mean', *HistoryBuffer._statistics_methods
    }
    if (obj is HistoryBuffer
            or isinstance(obj, HistoryBuffer)) and name in methods:
        return getattr(obj, name)
    raise pickle.UnpicklingError(
        f'checkpoint asks for getattr({obj!r:.60}, {name!r}); only '
        "HistoryBuffer's statistics methods are allowed")


class RunnerCheckpointUnpickler(pickle.Unpickler):
    """Unpickler that resolves only :data:`ALLOWED_GLOBALS` (torch maps its
    storage types before this is asked)."""

    def find_class(self, module: str, name: str) -> Any:
        if module in ('builtins', '__builtin__') and name == 'getattr':
            return _history_buffer_method
        if (module, name) in ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(
            f'{module}.{name} is not among the types mmengine writes into a '
            'checkpoint; refusing to load it (see '
            'projects/paver/transfer/checkpoint_io.py)')


# torch.load takes a "pickle module": it needs Unpickler and load.
runner_checkpoint_pickle = types.ModuleType('runner_checkpoint_pickle')
runner_checkpoint_pickle.Unpickler = RunnerCheckpointUnpickler
runner_checkpoint_pickle.load = (
    lambda file, **kwargs: RunnerCheckpointUnpickler(file, **kwargs).load())


def load_runner_checkpoint(filename: str,
                           map_location: Optional[Any] = None) -> Any:
    """``torch.load`` of an mmengine Runner checkpoint with the allowlist.

    Args:
        filename (str): Checkpoint path.
        map_location: As for ``torch.load``.

    Raises:
        FileNotFoundError: The file does not exist.
        pickle.UnpicklingError: The file holds a global outside the
            allowlist.
    """
    filename = osp.expanduser(filename)
    if not osp.isfile(filename):
        raise FileNotFoundError(f'checkpoint not found: {filename}')
    try:
        return torch.load(
            filename,
            map_location=map_location,
            weights_only=False,
            pickle_module=runner_checkpoint_pickle)
    except (RuntimeError, EOFError) as err:
        # torch names no file ("failed finding central directory").
        raise RuntimeError(unreadable_checkpoint_message(filename, err)) \
            from err


def unreadable_checkpoint_message(filename: str, err: BaseException) -> str:
    """What to tell a user whose checkpoint cannot be read: the file, the
    reason, and the other checkpoints beside it to resume from instead."""
    folder = osp.dirname(osp.abspath(filename))
    others = sorted(
        f for f in os.listdir(folder)
        if f.endswith('.pth') and f != osp.basename(filename))
    hint = (f'; other checkpoints in {folder}: {", ".join(others)}'
            if others else '')
    return (f'cannot read checkpoint {filename} ({osp.getsize(filename)} '
            f'bytes): {type(err).__name__}: {err}. It is truncated or not a '
            'torch file, e.g. left by a process killed while saving; resume '
            f'from an earlier checkpoint{hint}')


def allow_runner_checkpoints() -> None:
    """Make mmengine read local checkpoints through
    :func:`load_runner_checkpoint` (resume, ``load_from``,
    ``load_checkpoint``).

    Call it from entry points that load checkpoints (tools/train.py,
    tools/test.py, the analysis tools); it replaces mmengine's loader for
    plain local paths in this process only.
    """
    from mmengine.runner.checkpoint import CheckpointLoader
    CheckpointLoader.register_scheme(
        prefixes='', force=True)(
            load_runner_checkpoint)


def _load_weights_only(path: str, map_location: str) -> Any:
    # mmap: a refused safe load costs no read of the tensors, and only the
    # tensors used are read; legacy (non-zip) files cannot be mapped.
    try:
        return torch.load(
            path, map_location=map_location, weights_only=True, mmap=True)
    except RuntimeError as e:
        if 'mmap' not in str(e) and 'zipfile' not in str(e):
            raise
    return torch.load(path, map_location=map_location, weights_only=True)


def read_checkpoint(path: str,
                    require_state_dict: bool = True,
                    map_location: str = 'cpu') -> Tuple[dict, 'OrderedDict']:
    """Load a checkpoint file and its (``module.``-free) state dict.

    ``torch.load(weights_only=True)`` is tried first; mmengine Runner
    checkpoints hold mmengine objects (message hub buffers), so they are
    then read with :func:`load_runner_checkpoint`.

    Args:
        path (str): Checkpoint file.
        require_state_dict (bool): Raise when the file holds no state dict;
            when False an empty one is returned instead.
        map_location (str): ``torch.load`` location. Defaults to 'cpu'.

    Returns:
        tuple[dict, OrderedDict]: The loaded object (a dict) and its state
        dict (``ckpt['state_dict']``, ``ckpt['model']``, or the dict itself
        when every value is a tensor).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: Not a torch file, not a dict, no state dict, or state
            dict entries that are not tensors (named in the message).
    """
    if not osp.isfile(path):
        raise FileNotFoundError(f'checkpoint not found: {path}')
    try:
        ckpt = _load_weights_only(path, map_location)
    except Exception:  # noqa: BLE001 - the safe unpickler raises anything
        # Not plain tensors and built-ins (e.g. an mmengine MessageHub), or
        # not a torch file at all: the allowlisted loader tells which.
        try:
            ckpt = load_runner_checkpoint(path, map_location)
        except Exception as e:  # noqa: BLE001 - any unreadable file
            raise ValueError(f'{path}: not a readable torch checkpoint '
                             f'({type(e).__name__}: {e})') from e
    if not isinstance(ckpt, dict):
        raise ValueError(f'{path}: expected a dict checkpoint, got '
                         f'{type(ckpt).__name__}')
    for key in ('state_dict', 'model'):
        if isinstance(ckpt.get(key), dict):
            state_dict = ckpt[key]
            break
    else:
        if ckpt and all(torch.is_tensor(v) for v in ckpt.values()):
            state_dict = ckpt
        elif require_state_dict:
            top = sorted(map(str, ckpt))[:10]
            raise ValueError(f'{path}: no state_dict in the checkpoint '
                             f'(top-level keys: {top})')
        else:
            state_dict = {}
    bad = [k for k, v in state_dict.items() if not torch.is_tensor(v)]
    if bad:
        raise ValueError(f'{path}: state_dict entries that are not tensors: '
                         f'{bad[:10]}')
    return ckpt, strip_module_prefix(state_dict)


def is_export(ckpt: Mapping) -> bool:
    """Whether a loaded checkpoint was written by the encoder export."""
    meta = ckpt.get('meta') if isinstance(ckpt, Mapping) else None
    return isinstance(meta, Mapping) and meta.get('format') == EXPORT_FORMAT


def checkpoint_kind(ckpt: Mapping, state_dict: Mapping[str, object]) -> str:
    """What a checkpoint is.

    Args:
        ckpt (Mapping): The loaded file (see :func:`read_checkpoint`).
        state_dict (Mapping[str, Tensor]): Its state dict.

    Returns:
        str: ``'export'`` (written by tools/export_encoder.py), ``'paver'``
        (a full PAVER pretraining checkpoint: encoder and PAVER head),
        ``'encoder'`` (encoder keys without a PAVER head, e.g. a VAD
        checkpoint) or ``'none'`` (no transferable key).
    """
    if is_export(ckpt):
        return 'export'
    if not any(is_transferable(k) for k in state_dict):
        return 'none'
    if any(k.startswith(PAVER_HEAD_PREFIX) for k in state_dict):
        return 'paver'
    return 'encoder'


def sha256_of(path: str, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(chunk), b''):
            h.update(block)
    return h.hexdigest()


def tensor_sha256(tensor: torch.Tensor) -> str:
    """Hex sha256 of a tensor's dtype, shape and bytes.

    ``sha256(f'{dtype}|{list(shape)}|' + tensor.numpy().tobytes())`` on a
    contiguous CPU copy: equal digests mean the same dtype, shape and
    values bit for bit, wherever the tensor was saved.
    """
    t = tensor.detach().cpu().contiguous()
    h = hashlib.sha256()
    h.update(f'{t.dtype}|{list(t.shape)}|'.encode())
    h.update(t.numpy().tobytes())
    return h.hexdigest()


def verify_file(path: str, obj: dict) -> int:
    """Re-read ``path`` with ``weights_only=True`` and compare every tensor
    (dtype, shape, values) and the meta.

    Args:
        path (str): The file just written.
        obj (dict): What was saved: ``{'state_dict': ..., 'meta': ...}``.

    Returns:
        int: Number of tensors compared.

    Raises:
        CheckpointWriteError: Unreadable, or a key, tensor or the meta
            differs (named in the message).
    """
    try:
        back = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as e:  # noqa: BLE001 - report any unreadable file
        raise CheckpointWriteError(
            f'{path}: torch.load(weights_only=True) failed: {e}') from e
    if set(back) != {'state_dict', 'meta'}:
        raise CheckpointWriteError(
            f'{path}: re-read top-level keys {sorted(back)}, '
            "expected ['meta', 'state_dict']")
    want, got = obj['state_dict'], back['state_dict']
    if list(got) != list(want):
        raise CheckpointWriteError(
            f'{path}: re-read keys differ: missing '
            f'{sorted(set(want) - set(got))[:10]}, extra '
            f'{sorted(set(got) - set(want))[:10]}')
    for k, t in want.items():
        r = got[k]
        if r.dtype != t.dtype or r.shape != t.shape or not torch.equal(r, t):
            raise CheckpointWriteError(
                f'{path}: re-read tensor {k} differs ({r.dtype} '
                f'{list(r.shape)} vs {t.dtype} {list(t.shape)})')
    if back['meta'] != obj['meta']:
        raise CheckpointWriteError(f'{path}: re-read meta differs')
    return len(want)


def write_atomic(obj: dict, out: str) -> int:
    """Save to a temporary file next to ``out``, verify it, then rename.

    An interrupted or refused write (error, Ctrl-C) leaves ``out`` as it
    was and no temporary file behind.

    Args:
        obj (dict): ``{'state_dict': dict[str, Tensor], 'meta': dict}``.
        out (str): Destination file.

    Returns:
        int: Number of tensors verified (see :func:`verify_file`).
    """
    out_dir = osp.dirname(osp.abspath(out))
    os.makedirs(out_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f'.{osp.basename(out)}.', suffix='.tmp', dir=out_dir)
    try:
        with os.fdopen(fd, 'wb') as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        verified = verify_file(tmp, obj)
        # mkstemp creates 0600; give the export the usual umask mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    except BaseException:
        if osp.exists(tmp):
            os.remove(tmp)
        raise
    return verified
