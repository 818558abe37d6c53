"""Does an encoder export fit a downstream config? For
``tools/check_downstream.py``.

Every contract row of the export (``meta['contract']``, the pretraining
config's numbers) is compared with the same row read from the downstream
model's own config file (:mod:`.downstream_config`); the rows that do not
change the transferred numbers (:data:`.downstream_config.SOFT_NAMES`)
only warn. The export's keys and shapes are then checked against the
encoder that config implies.
"""
from collections import OrderedDict
from typing import Dict, Mapping

import torch

from .comparison import compare, has_problems
from .contract import CONTRACT_NAMES, compare_contracts
from .downstream_config import (SOFT_NAMES, contract_from_mmcv1_config,
                                load_mmcv1_config, soft_rows)
from .downstream_targets import TARGETS
from .encoder_spec import expected_keys, spec_from_model_cfg
from .report import format_problems, format_rows

#: Verdicts, in the table.
OK, MISMATCH, UNKNOWN, WARNING = 'ok', 'MISMATCH', 'UNKNOWN', 'warning'


def check_downstream(export: str, config: str) -> Dict[str, object]:
    """Compare an export with a downstream config.

    Args:
        export (str): A file written by ``tools/export_encoder.py``.
        config (str): The downstream model's mmcv-1.x Python config.

    Returns:
        dict: ``rows`` [(field, pretrained, downstream, verdict)],
        ``mismatched`` / ``unknown`` / ``warnings`` (field names),
        ``keys`` (:func:`.comparison.compare` of the export's tensors
        against the config's encoder), ``target`` (the name of the target
        with that encoder, or None) and ``ok`` (bool: exit code 0).

    Raises:
        FileNotFoundError: A file does not exist.
        ValueError: The export is not an export or the config cannot be
            read (the message names the file).
    """
    try:
        obj = torch.load(export, map_location='cpu', weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f'export not found: {export}') from None
    except Exception as e:  # noqa: BLE001 - any unreadable file
        raise ValueError(f'{export}: not readable with '
                         f'torch.load(weights_only=True): {e}') from e
    meta = obj.get('meta') if isinstance(obj, Mapping) else None
    if not isinstance(meta, Mapping) or 'contract' not in meta:
        raise ValueError(f'{export}: no meta["contract"]; export it again '
                         'with tools/export_encoder.py')
    cfg = load_mmcv1_config(config)
    want = contract_from_mmcv1_config(cfg, config)
    have = meta['contract']
    verdicts = compare_contracts(have, want)
    rows = []
    for name in CONTRACT_NAMES:
        verdict = (
            MISMATCH if name in verdicts['mismatched'] else
            UNKNOWN if name in verdicts['unknown'] else OK)
        rows.append((name, have.get(name), want.get(name), verdict))
    have_soft = meta.get('contract_soft') or {}
    want_soft = soft_rows(cfg['model'])
    warnings = []
    for name in SOFT_NAMES:
        a, b = have_soft.get(name), want_soft.get(name)
        verdict = OK if a == b else WARNING
        if verdict == WARNING:
            warnings.append(name)
        rows.append((name, a, b, verdict))
    spec = spec_from_model_cfg(cfg['model'])
    # The target of this very config file if it is one, else by encoder.
    same = [n for n, t in TARGETS.items() if t.spec == spec]
    target = next((n for n in same if config.endswith(TARGETS[n].config)),
                  same[0] if same else None)
    expected = (
        TARGETS[target].expected_keys()
        if target is not None else expected_keys(spec))
    keys = compare(
        OrderedDict((k, tuple(v.shape)) for k, v in obj['state_dict'].items()),
        expected)
    return dict(
        rows=rows,
        mismatched=verdicts['mismatched'],
        unknown=verdicts['unknown'],
        warnings=warnings,
        keys=keys,
        target=target,
        ok=not (verdicts['mismatched'] or verdicts['unknown']
                or has_problems(keys)))


def format_downstream_check(export: str, config: str, result: Mapping) -> str:
    """The printed report: one table, then what to do."""
    lines = [
        f'export    : {export}', f'downstream: {config}',
        format_rows(('field', 'pretrained', 'downstream', 'verdict'),
                    result['rows'])
    ]
    keys = result['keys']
    n = len(keys['matched'])
    total = n + len(keys['missing']) + len(keys['mismatched'])
    if has_problems(keys):
        lines += [
            f'keys      : {n} of {total} encoder tensors fit',
            format_problems(keys)
        ]
    else:
        lines.append(f'keys      : all {n} encoder tensors fit' +
                     (f' ({result["target"]})' if result['target'] else ''))
    for name in result['mismatched']:
        lines.append(f'MISMATCH  : {name} (changes the transferred numbers)')
    for name in result['unknown']:
        lines.append(f'UNKNOWN   : {name} (not stated on one side; cannot '
                     'be checked)')
    for name in result['warnings']:
        lines.append(f'warning   : {name} differs (does not change the '
                     'transferred numbers)')
    lines.append('verdict   : ' + (
        'the export fits this config' if result['ok'] else 'does NOT fit'))
    return '\n'.join(lines)
