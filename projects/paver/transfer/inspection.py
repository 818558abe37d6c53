"""What a checkpoint file is, for ``tools/inspect_checkpoint.py``."""
from collections import OrderedDict
from typing import Dict

from .checkpoint_io import checkpoint_kind, read_checkpoint
from .comparison import compare, non_finite
from .downstream_targets import TARGETS, closest_target
from .encoder_spec import expected_keys, infer_spec
from .key_schema import GROUP_NAMES, group_of, is_transferable, module_of

# Plain meta fields the report shows.
_META_KEYS = ('format', 'target', 'epoch', 'iter', 'config_name',
              'experiment_name', 'source_checkpoint', 'source_sha256', 'date',
              'time', 'image_normalisation', 'contract', 'contract_check')


def _row_name(key: str) -> str:
    """Table row: a transfer group, or the non-transferable module."""
    group = group_of(key)
    if group is not None:
        return group
    return module_of(key) + ' (not transferred)'


def inspect_checkpoint(path: str) -> Dict[str, object]:
    """Everything the inspect report prints, as a dict.

    Args:
        path (str): Checkpoint file: a PAVER (Runner) checkpoint, an
            export, a VAD checkpoint, a bare state dict, or anything else.

    Returns:
        dict: ``kind`` (see :func:`.checkpoint_io.checkpoint_kind`),
        ``top_level`` (entries of the file), ``table`` (row -> (tensors,
        parameters)), ``spec`` (EncoderSpec | None, read from the shapes),
        ``target`` (the closest target's name | None), ``problems``
        (:func:`.comparison.compare` against that target plus
        ``non_finite``; None without a target), ``non_finite``, ``meta``
        (selected plain fields) and ``num_tensors``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: ``path`` is not a readable torch checkpoint.
    """
    ckpt, state_dict = read_checkpoint(path, require_state_dict=False)
    kind = checkpoint_kind(ckpt, state_dict)
    rows: Dict[str, list] = OrderedDict((g, [0, 0]) for g in GROUP_NAMES)
    for k, v in state_dict.items():
        row = rows.setdefault(_row_name(k), [0, 0])
        row[0] += 1
        row[1] += int(v.numel())
    table = OrderedDict((g, tuple(r)) for g, r in rows.items() if r[0])
    shapes = OrderedDict((k, tuple(v.shape)) for k, v in state_dict.items()
                         if is_transferable(k))
    spec = infer_spec(shapes) if shapes else None
    target = closest_target(spec)
    exported = (ckpt.get('meta') or {}).get('target') if isinstance(
        ckpt.get('meta'), dict) else None
    if (target is not None and exported in TARGETS
            and TARGETS[exported].spec == TARGETS[target].spec):
        # An export names its target; one encoder may have several
        # (VAD-Base on nuScenes and on Bench2Drive).
        target = exported
    problems = None
    if target is not None:
        problems = compare(shapes, expected_keys(TARGETS[target].spec))
    bad = non_finite(state_dict)
    if problems is not None:
        problems['non_finite'] = bad
    raw_meta = ckpt.get('meta') if isinstance(ckpt.get('meta'), dict) else {}
    meta = OrderedDict()
    for key in _META_KEYS:
        if key in raw_meta and isinstance(raw_meta[key],
                                          (str, int, float, dict, list)):
            meta[key] = raw_meta[key]
    bare = state_dict and not any(k in ckpt for k in ('state_dict', 'model'))
    return dict(
        kind=kind,
        top_level=['<bare state dict>'] if bare else [str(k) for k in ckpt],
        table=table,
        spec=spec,
        target=target,
        problems=problems,
        non_finite=bad,
        meta=meta,
        num_tensors=len(state_dict))
