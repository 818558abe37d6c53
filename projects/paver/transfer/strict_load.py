"""Strict checkpoint loading for evaluation.

mmengine's Runner loads ``load_from`` non-strictly: a checkpoint of another
model size loads with a size-mismatch warning per tensor, and an
encoder-only export loads with a random PAVER head; both then "evaluate".
Evaluation must measure the model it names, so it checks the checkpoint key
by key and shape by shape first.
"""
from typing import Mapping

from torch import nn

from .checkpoint_io import checkpoint_kind, read_checkpoint
from .comparison import compare, has_problems, non_finite
from .report import format_problems


class CheckpointMismatchError(RuntimeError):
    """A checkpoint that does not fit the model it is evaluated with."""


def check_checkpoint_fits(model: nn.Module,
                          checkpoint: str,
                          config: str = '') -> Mapping[str, int]:
    """Raise unless ``checkpoint`` holds exactly ``model``'s tensors.

    Args:
        model (nn.Module): The built model (a DDP wrapper is unwrapped).
        checkpoint (str): Checkpoint file.
        config (str): Config path, for the message.

    Returns:
        dict: ``num_tensors`` checked.

    Raises:
        CheckpointMismatchError: naming the checkpoint, the config, its kind
            (an encoder export says so) and the missing, unexpected and
            shape-mismatched keys, or tensors holding NaN / inf.
    """
    model = getattr(model, 'module', model)
    ckpt, state_dict = read_checkpoint(checkpoint)
    own = model.state_dict()
    problems = compare({k: tuple(v.shape)
                        for k, v in state_dict.items()},
                       {k: tuple(v.shape)
                        for k, v in own.items()})
    problems['non_finite'] = non_finite(state_dict)
    if not has_problems(problems):
        return dict(num_tensors=len(own))
    kind = checkpoint_kind(ckpt, state_dict)
    hint = {
        'export':
        ' It is an encoder export (tools/export_encoder.py), which '
        'has no PAVER head: evaluate the pretraining checkpoint it was '
        'exported from.',
        'encoder':
        ' It holds an encoder without a PAVER head.',
        'none':
        ' It holds no PAVER encoder at all.',
    }.get(kind, '')
    where = f' with {config}' if config else ''
    raise CheckpointMismatchError(
        f'{checkpoint} does not fit the model{where} ({kind} checkpoint, '
        f'{len(state_dict)} tensors; the model has {len(own)}).{hint}\n' +
        format_problems(problems, found='checkpoint', expected='model'))
