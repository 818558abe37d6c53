"""A local file backend whose writes are atomic, for checkpoints.

mmengine's ``LocalBackend.put`` opens the target and writes into it, so a
process killed during a save leaves a truncated ``iter_N.pth`` (and a
``last_checkpoint`` pointing at it) that a later ``--resume`` cannot read.
This backend writes through :func:`projects.paver.transfer.atomic_write`:
a reader sees the old file or the new one, never half of one, and the file
has the mode a plain ``open(path, 'wb')`` gives. Select it with
``CheckpointHook(backend_args=dict(backend='paver_atomic_local'))``.
"""
from pathlib import Path
from typing import Union

from mmengine.fileio import LocalBackend, register_backend

from ..transfer.checkpoint_io import atomic_write


@register_backend('paver_atomic_local')
class PaverAtomicLocalBackend(LocalBackend):
    """``LocalBackend`` with atomic ``put`` / ``put_text``."""

    def put(self, obj: bytes, filepath: Union[str, Path]) -> None:
        atomic_write(str(filepath), lambda f: f.write(obj))

    def put_text(self,
                 obj: str,
                 filepath: Union[str, Path],
                 encoding: str = 'utf-8') -> None:
        atomic_write(str(filepath), lambda f: f.write(obj.encode(encoding)))
