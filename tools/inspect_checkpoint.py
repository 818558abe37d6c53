"""A short human report of any checkpoint.

Usage::

    python tools/inspect_checkpoint.py FILE

Prints what the file is (a full PAVER pretraining checkpoint, an encoder
export from tools/export_encoder.py, a checkpoint with encoder keys but no
PAVER head such as VAD's, or neither), its top-level entries, a table of
tensors and parameters per group, the BEV size, encoder depth and feature
levels read from the shapes, the VAD target they match and how complete the
encoder is against it (missing / unexpected / shape-mismatched / NaN-inf).
Exit code 0 when the file could be read, 1 otherwise.
"""
import argparse
import os.path as osp
import sys
from collections import OrderedDict
from typing import Dict, Optional, Sequence


# The key specification comes through export_encoder's loader, which needs
# neither mmdet3d nor an installed plugin (so this runs in VAD's mmcv 1.x env).
sys.path.insert(0, osp.dirname(osp.abspath(__file__)))
from export_encoder import tk  # noqa: E402

KIND_TEXT = {
    'paver': 'full PAVER pretraining checkpoint (encoder + PAVER head)',
    'export': 'PAVER encoder export (tools/export_encoder.py)',
    'encoder': 'encoder keys without a PAVER head (e.g. a VAD checkpoint)',
    'none': 'neither: no transferable encoder key',
}


# (meta key, label) in print order.
_META_LABELS = (('format', 'format'), ('target', 'exported'),
                ('config_name', 'config'), ('experiment_name', 'experiment'),
                ('epoch', 'epoch'), ('iter', 'iter'),
                ('source_checkpoint', 'source'), ('source_sha256', 'sha256'),
                ('date', 'date'), ('time', 'saved at'))


def _row_name(key: str) -> str:
    """Table row: a transfer group, or the non-transferable module."""
    group = tk.group_of(key)
    if group is not None:
        return group
    parts = key.split('.')
    depth = 3 if key.startswith(tk.TRANSFORMER) else (
        2 if key.startswith(tk.HEAD) else 1)
    return '.'.join(parts[:depth]) + ' (not transferred)'


def inspect(path: str) -> Dict[str, object]:
    """Everything the report prints, as a dict (used by the tests).

    Args:
        path (str): Checkpoint file.

    Returns:
        dict: ``kind``, ``top_level``, ``table`` (row -> (tensors,
        parameters)), ``spec`` (EncoderSpec | None), ``target`` (str |
        None), ``problems`` (see ``transfer_keys.compare``, plus
        ``non_finite``), ``meta`` (selected plain fields), ``num_tensors``.
    """
    ckpt, state_dict = tk.read_checkpoint(path, require_state_dict=False)
    kind = tk.checkpoint_kind(ckpt, state_dict)
    rows: Dict[str, list] = OrderedDict(
        (g, [0, 0]) for g in tk.GROUP_NAMES)
    for k, v in state_dict.items():
        row = rows.setdefault(_row_name(k), [0, 0])
        row[0] += 1
        row[1] += int(v.numel())
    table = OrderedDict((g, tuple(r)) for g, r in rows.items() if r[0])
    shapes = OrderedDict((k, tuple(v.shape)) for k, v in state_dict.items()
                         if tk.is_transferable(k))
    spec = tk.infer_spec(shapes) if shapes else None
    target = tk.closest_target(spec)
    problems = None
    if target is not None:
        problems = tk.compare(shapes, tk.expected_keys(tk.TARGETS[target]))
    non_finite = tk.non_finite(state_dict)
    if problems is not None:
        problems['non_finite'] = non_finite
    raw_meta = ckpt.get('meta') if isinstance(ckpt.get('meta'), dict) else {}
    meta = OrderedDict()
    for key in ('format', 'target', 'epoch', 'iter', 'config_name',
                'experiment_name', 'source_checkpoint', 'source_sha256',
                'date', 'time', 'image_normalisation'):
        if key in raw_meta and isinstance(
                raw_meta[key], (str, int, float, dict, list)):
            meta[key] = raw_meta[key]
    bare = state_dict and not any(k in ckpt for k in ('state_dict', 'model'))
    return dict(kind=kind, top_level=['<bare state dict>'] if bare
                else [str(k) for k in ckpt], table=table, spec=spec,
                target=target, problems=problems, non_finite=non_finite,
                meta=meta, num_tensors=len(state_dict))


def format_report(path: str, info: Dict[str, object]) -> str:
    """The printed report."""
    lines = [f'{path} ({osp.getsize(path) / 2**20:.1f} MiB)',
             f'  kind      : {KIND_TEXT[info["kind"]]}',
             f'  top level : {", ".join(map(str, info["top_level"]))}',
             f'  tensors   : {info["num_tensors"]}']
    meta = info['meta']
    for k, label in _META_LABELS:
        if k in meta and not (k == 'experiment_name'
                              and 'config_name' in meta):
            lines.append(f'  {label:<10}: {meta[k]}')
    spec = info['spec']
    if spec is not None:
        lines.append(f'  BEV       : {spec.bev_h} rows (y) x {spec.bev_w} '
                     'columns (x)')
        lines.append(f'  encoder   : {spec.num_layers} layers, '
                     f'{spec.num_levels} feature level(s), ResNet-'
                     f'{spec.depth} stages {list(spec.backbone_out_indices)}')
    problems = info['problems']
    if info['target'] is not None and problems is not None:
        bad = {k: len(problems[k]) for k in ('missing', 'unexpected',
                                             'mismatched', 'non_finite')}
        if any(bad.values()):
            verdict = 'NOT transferable as is: ' + ', '.join(
                f'{n} {k.replace("_", "-")}' for k, n in bad.items() if n)
        else:
            verdict = (f'complete, all {len(problems["matched"])} encoder '
                       'tensors match')
        lines.append(f'  target    : {info["target"]} -> {verdict}')
    elif info['kind'] != 'none':
        lines.append('  target    : none of ' + ', '.join(sorted(tk.TARGETS)))
    norm = info['meta'].get('image_normalisation')
    if norm:
        lines.append(f'  img norm  : {norm}')
    lines += ['', tk.format_table(info['table'])]
    if problems is not None and any(
            problems[k] for k in ('missing', 'unexpected', 'mismatched',
                                  'non_finite')):
        lines += ['', tk.format_problems(problems, limit=10)]
    elif info['non_finite']:
        lines += ['', tk.format_problems(
            dict(non_finite=info['non_finite']), limit=10)]
    return '\n'.join(lines)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description='Describe a checkpoint')
    parser.add_argument('checkpoint', help='checkpoint file (.pth)')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    try:
        info = inspect(args.checkpoint)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f'inspect_checkpoint: cannot read {args.checkpoint}: {e}',
              file=sys.stderr)
        return 1
    print(format_report(args.checkpoint, info))
    return 0


if __name__ == '__main__':
    sys.exit(main())
