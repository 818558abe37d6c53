"""Loading mmengine Runner checkpoints under torch >= 2.6, narrowly.

mmengine 0.10.7 calls ``torch.load`` without ``weights_only`` (resume,
``load_from``, ``tools/test.py``, ``load_checkpoint``). Since torch 2.6 that
means ``weights_only=True``, which refuses what mmengine itself pickles into
every checkpoint: the message hub's ``HistoryBuffer`` (whose statistics are
bound methods, pickled through ``getattr``) and numpy arrays and scalars. So
out of the box a checkpoint of this very training can be neither resumed nor
tested.

Turning the safety off (``weights_only=False`` or
``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD``) would let a checkpoint run any code. The
loader here instead unpickles with an explicit allowlist of exactly the
globals mmengine writes, and resolves ``getattr`` only to a HistoryBuffer's
own statistics methods. Anything else is refused with its name.
"""
import os.path as osp
import pickle
import types
from typing import Any, Optional

import torch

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


def _history_buffer_method(obj: Any, name: str) -> Any:
    """``getattr`` as HistoryBuffer's pickled state needs it, and no more."""
    from mmengine.logging.history_buffer import HistoryBuffer
    # HistoryBuffer pickles its statistics table as getattr(HistoryBuffer,
    # 'min'), getattr(HistoryBuffer, 'max'), ...
    # Its table is filled lazily, so the four built-ins are listed here.
    methods = {'min', 'max', 'current', 'mean', *HistoryBuffer._statistics_methods}
    if (obj is HistoryBuffer or isinstance(obj, HistoryBuffer)) and name in methods:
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
            'projects/paver/engine/runner_checkpoints.py)')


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
        pickle.UnpicklingError: The file holds a global outside the allowlist.
    """
    filename = osp.expanduser(filename)
    if not osp.isfile(filename):
        raise FileNotFoundError(f'checkpoint not found: {filename}')
    return torch.load(filename, map_location=map_location, weights_only=False,
                      pickle_module=runner_checkpoint_pickle)


def allow_runner_checkpoints() -> None:
    """Make mmengine read local checkpoints through
    :func:`load_runner_checkpoint` (resume, ``load_from``, ``load_checkpoint``).

    Call it from entry points that load checkpoints (tools/train.py,
    tools/test.py, the analysis tools); it replaces mmengine's loader for
    plain local paths in this process only.
    """
    from mmengine.runner.checkpoint import CheckpointLoader
    CheckpointLoader.register_scheme(prefixes='', force=True)(
        load_runner_checkpoint)
