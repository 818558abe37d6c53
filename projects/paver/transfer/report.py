"""Every text the transfer tools print: the group table, the problem list,
the export report and the inspect report.

Tables go through ``terminaltables`` (installed with the OpenMMLab stack);
nothing here imports torch.
"""
import os.path as osp
from collections import OrderedDict
from typing import List, Mapping, Optional, Sequence, Tuple

from terminaltables import AsciiTable

from .comparison import PROBLEM_KINDS, has_problems
from .downstream_targets import TARGETS

#: Problem list headers of the export and the inspect tool.
KEY_TITLES = {
    'missing': '{n} missing key(s)',
    'unexpected': '{n} unexpected key(s)',
    'mismatched': '{n} mismatched key(s)',
    'non_finite': '{n} non-finite key(s)',
}

#: What ``checkpoint_kind`` means, in the export report.
EXPORT_KIND_TEXT = {
    'paver': 'full PAVER pretraining checkpoint',
    'export': 'PAVER encoder export',
    'encoder': 'checkpoint with encoder keys but no PAVER head',
    'none': 'no transferable encoder key',
}

#: What ``checkpoint_kind`` means, in the inspect report.
INSPECT_KIND_TEXT = {
    'paver': 'full PAVER pretraining checkpoint (encoder + PAVER head)',
    'export': 'PAVER encoder export (tools/export_encoder.py)',
    'encoder': 'encoder keys without a PAVER head (e.g. a VAD checkpoint)',
    'none': 'neither: no transferable encoder key',
}

# (meta key, label) in the inspect report's order.
_META_LABELS = (('format', 'format'), ('target', 'exported'),
                ('config_name', 'config'), ('experiment_name', 'experiment'),
                ('epoch', 'epoch'), ('iter', 'iter'),
                ('source_checkpoint', 'source'), ('source_sha256', 'sha256'),
                ('date', 'date'), ('time', 'saved at'))


def format_table(table: Mapping[str, Tuple[int, int]],
                 title: str = 'group') -> str:
    """Tensors and parameters per row, with a total row.

    Args:
        table (Mapping[str, tuple[int, int]]): Row -> (tensors,
            parameters), e.g. from :func:`.comparison.group_table`.
        title (str): Header of the first column.

    Returns:
        str: An ASCII table; numbers right-aligned, thousands separated.
    """
    rows = [[title, 'tensors', 'parameters']]
    rows += [[g, str(n), f'{p:,d}'] for g, (n, p) in table.items()]
    rows.append([
        'total',
        str(sum(n for n, _ in table.values())),
        f'{sum(p for _, p in table.values()):,d}'
    ])
    out = AsciiTable(rows)
    out.inner_footing_row_border = True
    out.justify_columns = {1: 'right', 2: 'right'}
    return out.table


def format_rows(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """Any rows as an ASCII table (values printed with ``str``)."""
    return AsciiTable([list(header)] + [[str(v) for v in row]
                                        for row in rows]).table


def format_problems(problems: Mapping[str, Sequence[Tuple[str, object]]],
                    limit: int = 20,
                    titles: Optional[Mapping[str, str]] = None,
                    found: str = 'shape',
                    expected: str = 'expected',
                    shape_prefix: str = 'shape ') -> str:
    """The missing / unexpected / mismatched / non-finite keys with shapes.

    Args:
        problems (Mapping): As :func:`.comparison.compare` returns, plus an
            optional ``non_finite`` [(key, text)].
        limit (int): Keys listed per kind; the rest are counted.
        titles (Mapping[str, str], optional): Header per kind, formatted
            with ``n`` (the count). Defaults to :data:`KEY_TITLES`.
        found (str): Label of the found shape of a mismatch.
        expected (str): Label of the expected shape of a mismatch.
        shape_prefix (str): Written before a missing/unexpected shape.

    Returns:
        str: One header line per non-empty kind, then one line per key:
        ``key: shape [..], expected [..]`` or ``key: shape [..]``.
    """
    titles = KEY_TITLES if titles is None else titles
    lines = []
    for kind in PROBLEM_KINDS:
        entries = list(problems.get(kind) or [])
        if not entries or kind not in titles:
            continue
        lines.append(titles[kind].format(n=len(entries)) + ':')
        for key, info in entries[:limit]:
            if kind == 'mismatched':
                got, want = info
                lines.append(f'  {key}: {found} {list(got)}, {expected} '
                             f'{list(want)}')
            elif kind == 'non_finite':
                lines.append(f'  {key}: {info}')
            else:
                lines.append(f'  {key}: {shape_prefix}{list(info)}')
        if len(entries) > limit:
            lines.append(f'  ... and {len(entries) - limit} more')
    return '\n'.join(lines)


def format_export_report(result: Mapping, out: str, verified: int) -> str:
    """The text printed after a successful export.

    Args:
        result (Mapping): From :func:`.export.build_export`.
        out (str): The file written.
        verified (int): Tensors re-read and found identical.
    """
    meta = result['meta']
    spec = TARGETS[meta['target']].spec
    when = ', '.join(f'{k} {meta[k]}' for k in ('epoch', 'iter')
                     if meta[k] is not None) or 'epoch/iter unknown'
    dropped = ', '.join(f'{k} ({n})' for k, n in result['dropped'].items())
    not_copied = (f'; not copied: {", ".join(result["dropped_top"])}'
                  if result['dropped_top'] else '')
    lines = [
        'PAVER encoder export',
        f'  source  : {meta["source_checkpoint"]}',
        f'  sha256  : {meta["source_sha256"]}',
        f'  kind    : {EXPORT_KIND_TEXT[result["kind"]]}; {when}',
        f'  config  : {meta["config_name"] or "unknown"}',
        f'  target  : {meta["target"]} ({spec.summary()})',
        f'  dropped : {dropped or "nothing"}{not_copied}',
        f'  norm    : {meta["image_normalisation"] or "unknown"}',
    ]
    lines += format_contract_check(meta)
    lines += [
        '',
        format_table(
            OrderedDict((g, (v['tensors'], v['parameters']))
                        for g, v in meta['groups'].items())),
        '',
        f'wrote {out} ({osp.getsize(out) / 2**20:.1f} MiB); re-read with '
        f'weights_only=True, {verified} tensors identical',
    ]
    return '\n'.join(lines)


def format_contract_check(meta: Mapping) -> List[str]:
    """Lines naming the contract rows of an export that differ from (or
    cannot be checked against) its target's downstream config."""
    check = meta.get('contract_check') or {}
    if not check or meta.get('target') not in TARGETS:
        return []
    want = TARGETS[meta['target']].contract()
    have = meta.get('contract') or {}
    lines = []
    if check.get('mismatched'):
        lines.append(f'  WARNING : {len(check["mismatched"])} contract '
                     f'row(s) differ from {check["downstream"]}; the '
                     'downstream config must match the pretraining '
                     '(tools/check_downstream.py checks the one you use):')
        lines += [
            f'    {name}: pretrained {have.get(name)}, downstream '
            f'{want.get(name)}' for name in check['mismatched']
        ]
    if check.get('unknown'):
        lines.append('  unknown : no pretraining config in the checkpoint '
                     'for ' + ', '.join(check['unknown']))
    return lines


def format_inspection(path: str, info: Mapping) -> str:
    """The inspect tool's report.

    Args:
        path (str): The file inspected.
        info (Mapping): From :func:`.inspection.inspect_checkpoint`.
    """
    lines = [
        f'{path} ({osp.getsize(path) / 2**20:.1f} MiB)',
        f'  kind      : {INSPECT_KIND_TEXT[info["kind"]]}',
        f'  top level : {", ".join(map(str, info["top_level"]))}',
        f'  tensors   : {info["num_tensors"]}'
    ]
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
        bad = {k: len(problems[k]) for k in PROBLEM_KINDS}
        if any(bad.values()):
            verdict = 'NOT transferable as is: ' + ', '.join(
                f'{n} {k.replace("_", "-")}' for k, n in bad.items() if n)
        else:
            verdict = (f'complete, all {len(problems["matched"])} encoder '
                       'tensors match')
        lines.append(f'  target    : {info["target"]} -> {verdict}')
    elif info['kind'] != 'none':
        lines.append('  target    : none of ' + ', '.join(sorted(TARGETS)))
    norm = meta.get('image_normalisation')
    if norm:
        lines.append(f'  img norm  : {norm}')
    lines += format_contract_check(meta)
    lines += ['', format_table(info['table'])]
    if problems is not None and has_problems(problems):
        lines += ['', format_problems(problems, limit=10)]
    elif info['non_finite']:
        lines += [
            '',
            format_problems(dict(non_finite=info['non_finite']), limit=10)
        ]
    return '\n'.join(lines)
