"""Loading mmengine Runner checkpoints under torch >= 2.6."""
import os

_NO_WEIGHTS_ONLY = 'TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD'


def allow_runner_checkpoints() -> None:
    """Let mmengine load the Runner checkpoints that the user names.

    mmengine 0.10.7 calls ``torch.load`` without ``weights_only`` (resume,
    ``load_from``, ``tools/test.py``, ``load_checkpoint``). Since torch 2.6 that
    means ``weights_only=True``, which refuses the ``HistoryBuffer`` and numpy
    objects that mmengine itself pickles into every checkpoint's message hub,
    so a checkpoint of this very training could not be resumed or tested.
    This restores torch's earlier default for calls that do not choose, and
    only for this process; call it from entry points that load checkpoints
    the user chose. Calls that pass ``weights_only`` (the encoder export and
    its checks) are unaffected.
    """
    os.environ.setdefault(_NO_WEIGHTS_ONLY, '1')
