"""Export the transferable BEV encoder of a PAVER checkpoint for a
downstream model (docs/method.md, section 7).

Keeps exactly the encoder keys of the target (image backbone with its BN
statistics, FPN, BEV queries, positional encoding, level and camera
embeddings, CAN-bus MLP, encoder layers) under the downstream's names and
writes a plain ``{'state_dict': {name: tensor}, 'meta': {built-in
values}}`` that ``torch.load(..., weights_only=True)`` and VAD's mmcv 1.x
``load_from`` read.

VAD loads ``load_from`` non-strictly and skips a tensor whose shape differs
with only a warning, so the export refuses (offending keys and shapes
listed) when a key is missing or unexpected, a shape differs from the
target, or a tensor holds NaN/inf. The file is written to a temporary name,
re-read and compared tensor by tensor, then renamed: an interrupted export
leaves no partial output.

The meta records what must agree downstream (``contract``, read from the
pretraining config the checkpoint stores; see :mod:`.contract`), the rows
that differ from the target's downstream config (``contract_check``, shown
as a warning: the config a user fine-tunes with may differ from the
repository's) and the sha256 of every tensor (``tensor_sha256``).
"""
import datetime
import os.path as osp
import re
from collections import OrderedDict
from typing import Dict, Mapping, Optional

import torch

from .checkpoint_io import (EXPORT_FORMAT, EXPORT_FORMAT_VERSION,
                            checkpoint_kind, read_checkpoint, sha256_of,
                            tensor_sha256, write_atomic)
from .comparison import compare, group_table, has_problems, non_finite
from .contract import (compare_contracts, contract_from_paver_config,
                       contract_table)
from .downstream_config import soft_rows
from .downstream_targets import TARGETS, closest_target
from .encoder_spec import EncoderSpec, expected_keys, infer_spec
from .key_schema import CAMERA_ORDER, TRANSFORMER, is_transferable, module_of
from .report import format_export_report, format_problems


class ExportError(ValueError):
    """An export refused; the message lists the offending keys/shapes."""


def _plain(value):
    """``value`` if it is built from None/bool/int/float/str/list/dict."""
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


def _num_mismatched(contract: Mapping, target: str) -> int:
    """Contract rows of ``contract`` that differ from ``target``'s."""
    return len(
        compare_contracts(contract, TARGETS[target].contract())['mismatched'])


def _dropped_summary(state_dict: Mapping[str, torch.Tensor]) -> Dict[str, int]:
    """Tensors left out, per module: ``paver_head``, and for VAD-like
    checkpoints ``pts_bbox_head.<child>`` / ``...transformer.<child>``."""
    counts: Dict[str, int] = {}
    for k in state_dict:
        if not is_transferable(k):
            top = module_of(k)
            counts[top] = counts.get(top, 0) + 1
    return counts


def build_export(src: str, target: Optional[str] = None) -> dict:
    """Select, check and package the encoder of ``src`` (nothing written).

    Args:
        src (str): PAVER checkpoint (mmengine Runner layout, with or without
            ``module.`` prefixes) or an earlier export.
        target (str, optional): A name of :data:`TARGETS`; inferred from
            the tensor shapes when None, and checked when given.

    Returns:
        dict: ``state_dict`` (dict[str, Tensor], downstream names),
        ``meta`` (built-in values only), ``kind`` (of ``src``), ``dropped``
        (module -> tensors left out) and ``dropped_top`` (top-level entries
        of ``src`` not copied).

    Raises:
        ExportError: Unknown target, target mismatch, missing/unexpected
            keys, shape mismatches or NaN/inf tensors (all listed).
    """
    target_given = target
    if target is not None and target not in TARGETS:
        raise ExportError(f'--target {target!r}: expected one of '
                          f'{sorted(TARGETS)}')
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
    inferred = closest_target(inferred_spec)
    found = (
        inferred_spec.summary()
        if inferred_spec is not None else 'unknown size')
    if target is None:
        if inferred is None:
            raise ExportError(
                f'{src}: cannot infer the target from the checkpoint '
                f'({found}); pass --target one of {sorted(TARGETS)}')
        target = inferred
    downstream = TARGETS[target]
    spec = downstream.spec
    expected = expected_keys(spec)
    problems = compare(shapes, expected)
    # Fresh contiguous copies (the source may be memory-mapped): read once,
    # checked in memory, and no view into a larger storage gets pickled.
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

    src_meta = ckpt.get('meta') if isinstance(ckpt.get('meta'), dict) else {}
    src_cfg = _source_config(src_meta)
    contract = _pretraining_contract(src_meta, src_cfg, spec)
    if target_given is None:
        # Targets sharing this encoder (VAD-Base on nuScenes and on
        # Bench2Drive) differ in their inputs: take the one whose contract
        # the pretraining meets best (the first of them on a tie).
        target = min((n for n, t in TARGETS.items() if t.spec == spec),
                     key=lambda n: _num_mismatched(contract, n))
        downstream = TARGETS[target]
    check = compare_contracts(contract, downstream.contract())
    # A plain dict: nothing but str keys and tensors, downstream names.
    out_sd = {downstream.downstream_key(k): copies[k] for k in expected}
    table = group_table((k, copies[k].shape) for k in expected)
    meta = dict(
        format=EXPORT_FORMAT,
        format_version=EXPORT_FORMAT_VERSION,
        target=target,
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
        camera_order=list(contract.get('camera_order') or CAMERA_ORDER),
        image_normalisation=_image_normalisation(src_meta, src_cfg),
        contract=contract,
        contract_soft=_plain_value(src_meta['contract_soft'] if isinstance(
            src_meta.get('contract_soft'), Mapping) else soft_rows((
                src_cfg or {}).get('model') or {})),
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
    return dict(
        state_dict=out_sd,
        meta=meta,
        kind=kind,
        dropped=_dropped_summary(state_dict),
        dropped_top=[k for k in ckpt if k not in ('state_dict', 'meta')])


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
    verified = write_atomic(obj, out)
    if not quiet:
        print(format_export_report(result, out, verified))
    return result['meta']
