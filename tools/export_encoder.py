"""Export the transferable BEV encoder of a PAVER checkpoint for VAD.

Usage::

    python tools/export_encoder.py work_dirs/paver_vad-tiny/epoch_20.pth \\
        --out checkpoints/paver_vad-tiny_encoder.pth [--target vad-tiny]

Keeps exactly the keys of SPEC section 7 (image backbone with its BN
statistics, FPN, BEV queries, positional encoding, level and camera
embeddings, CAN-bus MLP, encoder layers) under VAD's names and writes a
plain ``{'state_dict': {name: tensor}, 'meta': {built-in values}}`` that
``torch.load(..., weights_only=True)`` and VAD's mmcv 1.x ``load_from`` read.

VAD loads ``load_from`` non-strictly and skips a tensor whose shape differs
with only a warning, so this tool refuses (exit code 1, offending keys and
shapes listed) when a key is missing or unexpected, a shape differs from
the target, or a tensor holds NaN/inf. The file is written to a temporary
name, re-read and compared tensor by tensor, then renamed: an interrupted
export leaves no partial output.
"""
import argparse
import datetime
import hashlib
import importlib.util
import os
import os.path as osp
import re
import sys
import tempfile
from collections import OrderedDict
from typing import Dict, Optional, Sequence

import torch

_TK_MODULE = 'projects.paver.models.transfer_keys'


def _transfer_keys():
    """The key specification module, without importing the plugin (which
    needs mmdet3d): reuse it if already imported, else load it by path."""
    if _TK_MODULE in sys.modules:
        return sys.modules[_TK_MODULE]
    if 'paver_transfer_keys' in sys.modules:
        return sys.modules['paver_transfer_keys']
    path = osp.join(osp.dirname(osp.dirname(osp.abspath(__file__))),
                    'projects', 'paver', 'models', 'transfer_keys.py')
    spec = importlib.util.spec_from_file_location('paver_transfer_keys',
                                                  path)
    module = importlib.util.module_from_spec(spec)
    sys.modules['paver_transfer_keys'] = module
    spec.loader.exec_module(module)
    return module


tk = _transfer_keys()

KIND_TEXT = {
    'paver': 'full PAVER pretraining checkpoint',
    'export': 'PAVER encoder export',
    'encoder': 'checkpoint with encoder keys but no PAVER head',
    'none': 'no transferable encoder key',
}


class ExportError(ValueError):
    """An export refused; the message lists the offending keys/shapes."""


def sha256_of(path: str, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(chunk), b''):
            h.update(block)
    return h.hexdigest()


def _plain(value):
    """``value`` if it is built from None/bool/int/float/str/list/dict."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        items = [_plain(v) for v in value]
        return None if any(i is None and v is not None
                           for i, v in zip(items, value)) else items
    return None


def _config_name(meta: dict) -> Optional[str]:
    """Config stem from mmengine's ``experiment_name`` (``{stem}_{time}``)."""
    for key in ('config_name', 'experiment_name'):
        name = meta.get(key)
        if isinstance(name, str) and name:
            return re.sub(r'_\d{8}_\d{6}$', '', name)
    return None


def _image_normalisation(meta: dict) -> Optional[Dict[str, object]]:
    """mean/std/bgr_to_rgb of the training ``data_preprocessor``, read from
    the config text mmengine stores in ``meta['cfg']`` (None if absent)."""
    if 'image_normalisation' in meta:
        return meta['image_normalisation']
    text = meta.get('cfg')
    if not isinstance(text, str):
        return None
    try:
        from mmengine.config import Config
        cfg = Config.fromstring(text, '.py')
        pre = cfg.model.get('data_preprocessor') or {}
    except Exception:  # noqa: BLE001 - an unparsable cfg just means unknown
        return None
    out = {k: _plain(pre.get(k)) for k in ('mean', 'std', 'bgr_to_rgb')}
    return out if any(v is not None for v in out.values()) else None


def _dropped_summary(state_dict: Dict[str, torch.Tensor]) -> Dict[str, int]:
    """Tensors left out, per module: ``paver_head``, and for VAD-like
    checkpoints ``pts_bbox_head.<child>`` / ``...transformer.<child>``."""
    counts: Dict[str, int] = {}
    for k in state_dict:
        if tk.is_transferable(k):
            continue
        parts = k.split('.')
        depth = 3 if k.startswith(tk.TRANSFORMER) else (
            2 if k.startswith(tk.HEAD) else 1)
        top = '.'.join(parts[:depth])
        counts[top] = counts.get(top, 0) + 1
    return counts


def build_export(src: str, target: Optional[str] = None) -> dict:
    """Select, check and package the encoder of ``src`` (nothing written).

    Args:
        src (str): PAVER checkpoint (mmengine Runner layout, with or without
            ``module.`` prefixes) or an earlier export.
        target (str, optional): ``'vad-tiny'`` or ``'vad-base'``; inferred
            from the tensor shapes when None, and checked when given.

    Returns:
        dict: ``{'state_dict': dict[str, Tensor], 'meta': dict}``.

    Raises:
        ExportError: Target mismatch, missing/unexpected keys, shape
            mismatches or NaN/inf tensors (all listed in the message).
    """
    if target is not None and target not in tk.TARGETS:
        raise ExportError(f'--target {target!r}: expected one of '
                          f'{sorted(tk.TARGETS)}')
    ckpt, state_dict = tk.read_checkpoint(src)
    kind = tk.checkpoint_kind(ckpt, state_dict)
    if kind == 'none':
        raise ExportError(
            f'{src}: no transferable encoder key among its '
            f'{len(state_dict)} tensors (expected e.g. img_backbone.*, '
            f'{tk.TRANSFORMER}encoder.*)')
    shapes = OrderedDict((k, tuple(v.shape)) for k, v in state_dict.items()
                         if tk.is_transferable(k))
    inferred_spec = tk.infer_spec(shapes)
    inferred = tk.closest_target(inferred_spec)
    found = (inferred_spec.summary()
             if inferred_spec is not None else 'unknown size')
    if target is None:
        if inferred is None:
            raise ExportError(
                f'{src}: cannot infer the target from the checkpoint '
                f'({found}); pass --target one of {sorted(tk.TARGETS)}')
        target = inferred
    spec = tk.TARGETS[target]
    expected = tk.expected_keys(spec)
    problems = tk.compare(shapes, expected)
    # Fresh contiguous copies (the source may be memory-mapped): read once,
    # checked in memory, and no view into a larger storage gets pickled.
    copies = {
        k: state_dict[k].detach().cpu().clone().contiguous()
        for k, _ in problems['matched']
    }
    problems['non_finite'] = tk.non_finite(copies)
    header = []
    if inferred is not None and inferred != target:
        header.append(f'{src} holds a {inferred} encoder ({found}), not '
                      f'{target} ({spec.summary()})')
    if header or any(problems[k] for k in ('missing', 'unexpected',
                                           'mismatched', 'non_finite')):
        if not header:
            header.append(f'{src}: encoder does not match {target} '
                          f'({spec.summary()}; checkpoint: {found})')
        raise ExportError('\n'.join(header + [tk.format_problems(problems)]
                                    ) + '\nnothing written')

    src_meta = ckpt.get('meta') if isinstance(ckpt.get('meta'), dict) else {}
    # A plain (ordered) dict: nothing but str keys and tensors.
    out_sd = {k: copies[k] for k in expected}
    table = tk.group_table((k, v.shape) for k, v in out_sd.items())
    meta = dict(
        format=tk.EXPORT_FORMAT,
        format_version=tk.EXPORT_FORMAT_VERSION,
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
        camera_order=list(tk.CAMERA_ORDER),
        image_normalisation=_image_normalisation(src_meta),
        num_tensors=len(out_sd),
        num_parameters=sum(int(v.numel()) for v in out_sd.values()),
        groups={g: dict(tensors=n, parameters=p)
                for g, (n, p) in table.items()},
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec='seconds'),
        torch_version=str(torch.__version__),  # TorchVersion is not built-in
        exporter='tools/export_encoder.py',
    )
    return dict(state_dict=out_sd, meta=meta, kind=kind,
                dropped=_dropped_summary(state_dict),
                dropped_top=[k for k in ckpt if k not in ('state_dict',
                                                          'meta')])


def assert_builtin(value, where: str = 'meta') -> None:
    """Raise unless ``value`` is made of exactly None/bool/int/float/str,
    list and dict with str keys (what an older torch/mmcv can unpickle)."""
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


def verify_file(path: str, obj: dict) -> int:
    """Re-read ``path`` with ``weights_only=True`` and compare every tensor
    (dtype, shape, values) and the meta; returns the tensors compared."""
    try:
        back = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as e:  # noqa: BLE001 - report any unreadable file
        raise ExportError(f'{path}: torch.load(weights_only=True) failed: '
                          f'{e}') from e
    if set(back) != {'state_dict', 'meta'}:
        raise ExportError(f'{path}: re-read top-level keys {sorted(back)}, '
                          "expected ['meta', 'state_dict']")
    want, got = obj['state_dict'], back['state_dict']
    if list(got) != list(want):
        raise ExportError(f'{path}: re-read keys differ: missing '
                          f'{sorted(set(want) - set(got))[:10]}, extra '
                          f'{sorted(set(got) - set(want))[:10]}')
    for k, t in want.items():
        r = got[k]
        if r.dtype != t.dtype or r.shape != t.shape or not torch.equal(r, t):
            raise ExportError(f'{path}: re-read tensor {k} differs ({r.dtype}'
                              f' {list(r.shape)} vs {t.dtype} '
                              f'{list(t.shape)})')
    if back['meta'] != obj['meta']:
        raise ExportError(f'{path}: re-read meta differs')
    return len(want)


def write_atomic(obj: dict, out: str) -> int:
    """Save to a temporary file next to ``out``, verify it, then rename.

    Returns:
        int: Number of tensors verified.
    """
    out_dir = osp.dirname(osp.abspath(out))
    os.makedirs(out_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f'.{osp.basename(out)}.', suffix='.tmp', dir=out_dir)
    try:
        with os.fdopen(fd, 'wb') as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        verified = verify_file(tmp, obj)
        # mkstemp creates 0600; give the export the usual umask mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    except BaseException:
        # Whatever stopped us (error, Ctrl-C), no partial file remains.
        if osp.exists(tmp):
            os.remove(tmp)
        raise
    return verified


def export_encoder(src: str, out: str, target: Optional[str] = None,
                   quiet: bool = False) -> dict:
    """Export, write atomically, verify and print the report.

    Args:
        src (str): Source checkpoint.
        out (str): Output file (replaced only after verification).
        target (str, optional): ``'vad-tiny'`` / ``'vad-base'``.
        quiet (bool): Print nothing.

    Returns:
        dict: The meta written.
    """
    if osp.exists(out) and osp.exists(src) and osp.samefile(src, out):
        raise ExportError(f'--out {out} is the source checkpoint')
    result = build_export(src, target)
    assert_builtin(result['meta'])
    obj = dict(state_dict=result['state_dict'], meta=result['meta'])
    verified = write_atomic(obj, out)
    meta = result['meta']
    if not quiet:
        print(report(meta, result, out, verified))
    return meta


def report(meta: dict, result: dict, out: str, verified: int) -> str:
    """The text printed after a successful export."""
    spec = tk.TARGETS[meta['target']]
    when = ', '.join(f'{k} {meta[k]}' for k in ('epoch', 'iter')
                     if meta[k] is not None) or 'epoch/iter unknown'
    dropped = ', '.join(f'{k} ({n})' for k, n in result['dropped'].items())
    lines = [
        'PAVER encoder export',
        f'  source  : {meta["source_checkpoint"]}',
        f'  sha256  : {meta["source_sha256"]}',
        f'  kind    : {KIND_TEXT[result["kind"]]}; {when}',
        f'  config  : {meta["config_name"] or "unknown"}',
        f'  target  : {meta["target"]} ({spec.summary()})',
        f'  dropped : {dropped or "nothing"}'
        + (f'; not copied: {", ".join(result["dropped_top"])}'
           if result['dropped_top'] else ''),
        f'  norm    : {meta["image_normalisation"] or "unknown"}',
        '',
        tk.format_table(
            OrderedDict((g, (v['tensors'], v['parameters']))
                        for g, v in meta['groups'].items())),
        '',
        f'wrote {out} ({osp.getsize(out) / 2**20:.1f} MiB); re-read with '
        f'weights_only=True, {verified} tensors identical',
    ]
    return '\n'.join(lines)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description='Export the PAVER BEV encoder for an unchanged VAD')
    parser.add_argument('checkpoint', help='PAVER checkpoint (.pth)')
    parser.add_argument('--out', required=True, help='output file')
    parser.add_argument('--target', choices=sorted(tk.TARGETS),
                        help='VAD variant; inferred and checked when given')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    try:
        export_encoder(args.checkpoint, args.out, args.target)
    except (ExportError, FileNotFoundError, ValueError) as e:
        print(f'export_encoder: refused: {e}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
