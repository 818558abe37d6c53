"""Comparing checkpoint tensors against what a target expects.

One comparison serves the export (checkpoint vs target), the inspect tool
and the ``PaverPretrained`` initialiser (checkpoint vs the module's own
state dict): key by key and shape by shape, plus NaN/inf.

torch is imported only by :func:`non_finite`.
"""
from collections import OrderedDict
from typing import Dict, Iterable, List, Mapping, Sequence, Tuple

from .encoder_spec import Shape
from .key_schema import GROUP_NAMES, group_of

#: Problem kinds in report order (``matched`` is not a problem).
PROBLEM_KINDS: Tuple[str, ...] = ('missing', 'unexpected', 'mismatched',
                                  'non_finite')

Problems = Dict[str, List[Tuple[str, object]]]


def compare(found: Mapping[str, Shape], expected: Mapping[str,
                                                          Shape]) -> Problems:
    """Key-by-key, shape-by-shape comparison.

    Args:
        found (Mapping[str, tuple[int]]): Key -> shape of what is there
            (the caller selects the keys, e.g. the transferable ones).
        expected (Mapping[str, tuple[int]]): Key -> shape of what should
            be there (a target's keys, or a module's state dict).

    Returns:
        dict: ``missing`` [(key, expected shape)], ``unexpected`` [(key,
        shape)], ``mismatched`` [(key, (found shape, expected shape))],
        ``matched`` [(key, shape)]; missing, mismatched and matched in
        ``expected`` order, unexpected in ``found`` order.
    """
    found = {k: tuple(s) for k, s in found.items()}
    out = dict(missing=[], unexpected=[], mismatched=[], matched=[])
    for k, shape in expected.items():
        if k not in found:
            out['missing'].append((k, tuple(shape)))
        elif found[k] != tuple(shape):
            out['mismatched'].append((k, (found[k], tuple(shape))))
        else:
            out['matched'].append((k, tuple(shape)))
    out['unexpected'] = [(k, s) for k, s in found.items() if k not in expected]
    return out


def has_problems(problems: Mapping[str, Sequence]) -> bool:
    """Whether any of :data:`PROBLEM_KINDS` is non-empty."""
    return any(problems.get(k) for k in PROBLEM_KINDS)


def non_finite(tensors: Mapping[str, object]) -> List[Tuple[str, str]]:
    """(key, 'N NaN, M inf of K values') for floating tensors with NaN/inf.

    A NaN or inf element always makes the sum non-finite, so a finite sum
    proves the tensor finite (one cheap reduction); the rest (including a
    sum that merely overflowed) are counted element by element.

    Args:
        tensors (Mapping[str, Tensor]): Name -> tensor.

    Returns:
        list[tuple[str, str]]: Offending names with their counts.
    """
    import torch
    out = []
    for k, t in tensors.items():
        if not (t.is_floating_point() or t.is_complex()):
            continue
        if bool(torch.isfinite(t.sum())):
            continue
        nan = int(torch.isnan(t).sum())
        inf = int(torch.isinf(t).sum())
        if nan or inf:
            out.append((k, f'{nan} NaN, {inf} inf of {t.numel()} values'))
    return out


def group_table(
    items: Iterable[Tuple[str, Sequence[int]]]
) -> 'OrderedDict[str, Tuple[int, int]]':
    """Tensors and elements per group, groups in key-schema order.

    Args:
        items (Iterable[tuple[str, tuple[int]]]): (key, shape) pairs; keys
            outside every group are counted under ``other``.

    Returns:
        OrderedDict[str, tuple[int, int]]: group -> (tensors, elements).
    """
    table = OrderedDict((g, [0, 0]) for g in GROUP_NAMES + ('other', ))
    for key, shape in items:
        numel = 1
        for d in shape:
            numel *= int(d)
        row = table[group_of(key) or 'other']
        row[0] += 1
        row[1] += numel
    return OrderedDict(
        (g, (n, p)) for g, (n, p) in table.items() if n or g != 'other')
