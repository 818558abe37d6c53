"""Export the transferable BEV encoder of a PAVER checkpoint for a
downstream model, and the export's report (docs/transfer.md, "Downstream
models"; docs/method.md section 7): exactly the target's encoder keys under the
downstream's names, refused on any key, shape or NaN/inf problem, written
atomically and re-read before it replaces ``out``.
"""
import datetime
import os.path as osp
import re
from collections import OrderedDict
from typing import Dict, List, Mapping, Optional, Tuple

import torch

from ..structures.conventions import VAD_CAMERA_ORDER
from .checkpoint_io import (EXPORT_FORMAT, EXPORT_FORMAT_VERSION, atomic_write,
                            checkpoint_kind, read_checkpoint, sha256_of,
                            tensor_sha256)
from .contract import (compare_contracts, contract_from_paver_config,
                       contract_table, soft_rows)
from .encoder_keys import (TRANSFORMER, EncoderSpec, compare, expected_keys,
                           format_problems, format_table, group_table,
                           has_problems, infer_spec, is_transferable,
                           module_of, non_finite, revise_keys)
from .targets import TARGETS, DownstreamTarget, find_target

#: What ``checkpoint_kind`` means, in the export report.
KIND_TEXT = {
    'paver': 'full PAVER pretraining checkpoint',
    'occupancy': 'full occupancy-baseline pretraining checkpoint',
    'export': 'PAVER encoder export',
    'encoder': 'checkpoint with encoder keys but no PAVER head',
    'none': 'no transferable encoder key',
}


class ExportError(ValueError):
    """An export refused; the message lists the offending keys/shapes."""


class CheckpointWriteError(ValueError):
    """A written file does not read back as what was saved."""


def _plain(value):
    """``value`` if it is None, bool, int, float or str, a list of such
    values if it is a list or tuple of them (nested), else None."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        items = [_plain(v) for v in value]
        return None if any(i is None and v is not None
                           for i, v in zip(items, value)) else items
    return None


def _config_name(meta: Mapping) -> Optional[str]:
    """Config stem from mmengine's ``experiment_name`` (``{stem}_{time}``)."""
    for key in ('config_name', 'experiment_name'):
        name = meta.get(key)
        if isinstance(name, str) and name:
            return re.sub(r'_\d{8}_\d{6}$', '', name)
    return None


def _source_config(meta: Mapping) -> Optional[Mapping]:
    """The pretraining config, parsed from the text mmengine stores in
    ``meta['cfg']`` (None if absent or unparsable)."""
    text = meta.get('cfg')
    if not isinstance(text, str):
        return None
    try:
        from mmengine.config import Config
        return Config.fromstring(text, '.py').to_dict()
    except Exception:  # noqa: BLE001 - an unparsable cfg just means unknown
        return None


def _image_normalisation(
        meta: Mapping, cfg: Optional[Mapping]) -> Optional[Dict[str, object]]:
    """mean/std/bgr_to_rgb of the training ``data_preprocessor``."""
    if 'image_normalisation' in meta:
        return meta['image_normalisation']
    if cfg is None:
        return None
    pre = (cfg.get('model') or {}).get('data_preprocessor') or {}
    out = {k: _plain(pre.get(k)) for k in ('mean', 'std', 'bgr_to_rgb')}
    return out if any(v is not None for v in out.values()) else None


def _pretraining_contract(meta: Mapping, cfg: Optional[Mapping],
                          spec: EncoderSpec) -> Dict[str, object]:
    """The source's contract: an export's own, else read from its config;
    rows the config does not give come from the (verified) shapes' spec,
    input rows without a config stay None (unknown)."""
    if isinstance(meta.get('contract'), Mapping):
        return dict(meta['contract'])
    contract = (
        contract_from_paver_config(cfg) if cfg is not None else contract_table(
            spec, None))
    for name, value in contract_table(spec, None).items():
        if contract.get(name) is None:
            contract[name] = value
    return {k: _plain_value(v) for k, v in contract.items()}


def _plain_value(value):
    """Lists, dicts and scalars of a contract row as built-in types."""
    if isinstance(value, Mapping):
        return {str(k): _plain_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_value(v) for v in value]
    return value


def _dropped_summary(state_dict: Mapping[str, torch.Tensor]) -> Dict[str, int]:
    """Tensors left out, per module: ``paver_head`` or ``occ_head``, and
    for VAD-like checkpoints ``pts_bbox_head.<child>`` /
    ``...transformer.<child>``."""
    counts: Dict[str, int] = {}
    for k in state_dict:
        if not is_transferable(k):
            top = module_of(k)
            counts[top] = counts.get(top, 0) + 1
    return counts


def _checked_encoder(src: str, target: Optional[str]) -> Tuple:
    """Read ``src`` and check its encoder against ``target`` (the one its
    shapes imply when None).

    Returns:
        tuple: The loaded file, its state dict, its kind, the target's
        spec and fresh contiguous copies of the encoder tensors (the
        source may be memory-mapped: read once, checked in memory, and no
        view into a larger storage gets pickled).

    Raises:
        ExportError: No encoder, no target to infer, or a key, shape or
            NaN/inf problem (all listed).
    """
    ckpt, state_dict = read_checkpoint(src)
    kind = checkpoint_kind(ckpt, state_dict)
    if kind == 'none':
        raise ExportError(
            f'{src}: no transferable encoder key among its '
            f'{len(state_dict)} tensors (expected e.g. img_backbone.*, '
            f'{TRANSFORMER}encoder.*)')
    shapes = OrderedDict((k, tuple(v.shape)) for k, v in state_dict.items()
                         if is_transferable(k))
    inferred_spec = infer_spec(shapes)
    inferred = find_target(inferred_spec, nearest=True)
    found = (
        inferred_spec.summary()
        if inferred_spec is not None else 'unknown size')
    if target is None:
        if inferred is None:
            raise ExportError(
                f'{src}: cannot infer the target from the checkpoint '
                f'({found}); pass --target one of {sorted(TARGETS)}')
        target = inferred
    spec = TARGETS[target].spec
    problems = compare(shapes, expected_keys(spec))
    copies = {
        k: state_dict[k].detach().cpu().clone().contiguous()
        for k, _ in problems['matched']
    }
    problems['non_finite'] = non_finite(copies)
    header = []
    if (inferred is not None and inferred != target
            and TARGETS[inferred].spec != spec):
        header.append(f'{src} holds a {inferred} encoder ({found}), not '
                      f'{target} ({spec.summary()})')
    if header or has_problems(problems):
        if not header:
            header.append(f'{src}: encoder does not match {target} '
                          f'({spec.summary()}; checkpoint: {found})')
        raise ExportError('\n'.join(header + [format_problems(problems)]) +
                          '\nnothing written')
    return ckpt, state_dict, kind, spec, copies


def _export_meta(src: str, kind: str, src_meta: Mapping,
                 src_cfg: Optional[Mapping], downstream: DownstreamTarget,
                 contract: Mapping, out_sd: Mapping[str, torch.Tensor],
                 table: Mapping) -> dict:
    """The export's meta, built-in values only."""
    spec = downstream.spec
    check = compare_contracts(contract, downstream.contract())
    soft = src_meta.get('contract_soft')
    if not isinstance(soft, Mapping):
        soft = soft_rows((src_cfg or {}).get('model') or {})
    return dict(
        format=EXPORT_FORMAT,
        format_version=EXPORT_FORMAT_VERSION,
        target=downstream.name,
        source_checkpoint=osp.abspath(src),
        source_sha256=sha256_of(src),
        source_kind=kind,
        epoch=_plain(src_meta.get('epoch')),
        iter=_plain(src_meta.get('iter')),
        config_name=_config_name(src_meta),
        bev_h=spec.bev_h,
        bev_w=spec.bev_w,
        num_encoder_layers=spec.num_layers,
        num_levels=spec.num_levels,
        backbone_out_indices=list(spec.backbone_out_indices),
        embed_dims=spec.embed_dims,
        # The pretraining's (its dataset's) order, else VAD's.
        camera_order=list(contract.get('camera_order') or VAD_CAMERA_ORDER),
        image_normalisation=_image_normalisation(src_meta, src_cfg),
        contract=contract,
        contract_soft=_plain_value(soft),
        contract_check=dict(
            downstream=f'{downstream.repo} {downstream.config}',
            mismatched=check['mismatched'],
            unknown=check['unknown']),
        tensor_sha256={k: tensor_sha256(v)
                       for k, v in out_sd.items()},
        num_tensors=len(out_sd),
        num_parameters=sum(int(v.numel()) for v in out_sd.values()),
        groups={
            g: dict(tensors=n, parameters=p)
            for g, (n, p) in table.items()
        },
        date=datetime.datetime.now(
            datetime.timezone.utc).isoformat(timespec='seconds'),
        torch_version=str(torch.__version__),  # TorchVersion isn't built-in
        exporter='tools/export_encoder.py',
    )


def build_export(src: str, target: Optional[str] = None) -> dict:
    """Select, check and package the encoder of ``src`` (nothing written).

    Args:
        src (str): PAVER checkpoint (mmengine Runner layout, with or without
            ``module.`` prefixes) or an earlier export.
        target (str, optional): A name of :data:`.targets.TARGETS`;
            inferred from the tensor shapes (and, among targets sharing an
            encoder, the pretraining contract) when None, checked when
            given.

    Returns:
        dict: ``state_dict`` (dict[str, Tensor], downstream names),
        ``meta`` (built-in values only), ``kind`` (of ``src``), ``dropped``
        (module -> tensors left out) and ``dropped_top`` (top-level entries
        of ``src`` not copied).

    Raises:
        ExportError: Unknown target, target mismatch, missing/unexpected
            keys, shape mismatches or NaN/inf tensors (all listed).
    """
    if target is not None and target not in TARGETS:
        raise ExportError(f'--target {target!r}: expected one of '
                          f'{sorted(TARGETS)}')
    ckpt, state_dict, kind, spec, copies = _checked_encoder(src, target)
    src_meta = ckpt.get('meta') if isinstance(ckpt.get('meta'), dict) else {}
    src_cfg = _source_config(src_meta)
    contract = _pretraining_contract(src_meta, src_cfg, spec)
    downstream = TARGETS[target or find_target(spec, contract=contract)]
    expected = list(expected_keys(spec))
    # A plain dict: nothing but str keys and tensors, downstream names.
    out_sd = {
        name: copies[k]
        for name, k in zip(
            revise_keys(expected, downstream.revise_keys), expected)
    }
    table = group_table((k, copies[k].shape) for k in expected)
    return dict(
        state_dict=out_sd,
        meta=_export_meta(src, kind, src_meta, src_cfg, downstream, contract,
                          out_sd, table),
        kind=kind,
        dropped=_dropped_summary(state_dict),
        dropped_top=[k for k in ckpt if k not in ('state_dict', 'meta')])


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


def write_export(obj: dict, out: str) -> int:
    """Write ``obj`` to ``out`` atomically, re-read and verified first (see
    :func:`.checkpoint_io.atomic_write`).

    Args:
        obj (dict): ``{'state_dict': dict[str, Tensor], 'meta': dict}``.
        out (str): Destination file.

    Returns:
        int: Number of tensors verified (see :func:`verify_file`).
    """
    return atomic_write(out, lambda f: torch.save(obj, f),
                        lambda tmp: verify_file(tmp, obj))


def assert_builtin(value, where: str = 'meta') -> None:
    """Raise unless ``value`` is made of exactly None/bool/int/float/str,
    list and dict with str keys (what an older torch/mmcv can unpickle).

    Raises:
        ExportError: Naming the path to the first offending value.
    """
    if value is None or type(value) in (bool, int, float, str):
        return
    if type(value) is list:
        for i, v in enumerate(value):
            assert_builtin(v, f'{where}[{i}]')
        return
    if type(value) is dict:
        for k, v in value.items():
            if type(k) is not str:
                raise ExportError(f'{where}: key {k!r} is not a str')
            assert_builtin(v, f'{where}.{k}')
        return
    raise ExportError(f'{where} is a {type(value).__module__}.'
                      f'{type(value).__qualname__}, not a built-in type')


def export_encoder(src: str,
                   out: str,
                   target: Optional[str] = None,
                   quiet: bool = False) -> dict:
    """Export, write atomically, verify and print the report.

    Args:
        src (str): Source checkpoint.
        out (str): Output file (replaced only after verification).
        target (str, optional): A name of :data:`TARGETS`.
        quiet (bool): Print nothing.

    Returns:
        dict: The meta written.

    Raises:
        ExportError: See :func:`build_export`; also when ``out`` is
            ``src``.
        CheckpointWriteError: The written file did not read back equal.
    """
    if osp.exists(out) and osp.exists(src) and osp.samefile(src, out):
        raise ExportError(f'--out {out} is the source checkpoint')
    result = build_export(src, target)
    assert_builtin(result['meta'])
    obj = dict(state_dict=result['state_dict'], meta=result['meta'])
    verified = write_export(obj, out)
    if not quiet:
        print(format_export_report(result, out, verified))
    return result['meta']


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


def format_export_report(result: Mapping, out: str, verified: int) -> str:
    """The text printed after a successful export.

    Args:
        result (Mapping): From :func:`build_export`.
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
        f'  kind    : {KIND_TEXT[result["kind"]]}; {when}',
        f'  config  : {meta["config_name"] or "unknown"}',
        f'  target  : {meta["target"]} ({spec.summary()})',
        f'  dropped : {dropped or "nothing"}{not_copied}',
        f'  norm    : {meta["image_normalisation"] or "unknown"}',
    ]
    lines += format_contract_check(meta)
    lines += [
        '',
        format_table(('group', 'tensors', 'parameters'),
                     [(g, v['tensors'], v['parameters'])
                      for g, v in meta['groups'].items()],
                     total=True),
        '',
        f'wrote {out} ({osp.getsize(out) / 2**20:.1f} MiB); re-read with '
        f'weights_only=True, {verified} tensors identical',
    ]
    return '\n'.join(lines)
