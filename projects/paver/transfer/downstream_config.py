"""Reading a downstream model's own mmcv-1.x-style config file, without
mmcv 1.x or the downstream's plugin code, into the contract table.

hustvl/VAD, wzzheng/GenAD and Bench2DriveZoo configure their models with
mmcv 1.x Python config files: ``_base_`` files (paths relative to the
file) merged dict by dict under the file's own values (``_delete_=True``
replaces instead), then the file's variables. :func:`load_mmcv1_config`
does exactly that with the standard library, and
:func:`contract_from_mmcv1_config` reads the rows of
:data:`.contract.CONTRACT_NAMES` from the VAD layout: the model (backbone,
neck, ``pts_bbox_head`` with ``bev_h``/``bev_w`` and its transformer), the
train pipeline (``NormalizeMultiviewImage``,
``RandomScaleImageMultiViewImage``, ``PadMultiViewImage``) and the dataset
type (camera order of its info files). Bench2DriveZoo's UniAD configs have
the same layout (``BEVFormerTrackHead`` with ``bev_h``/``bev_w``,
``UniADPerceptionTransformer``) and no ``RandomScaleImageMultiViewImage``:
scale 1.

Standard library only.
"""
import copy
import os.path as osp
import re
import types
from collections import OrderedDict
from typing import Any, Dict, List, Mapping, Optional

from ..structures.conventions import B2D_CAMERA_ORDER, VAD_CAMERA_ORDER
from .contract import CONTRACT_NAMES, ImageNorm, contract_table, padded_size
from .encoder_spec import spec_from_model_cfg

#: Camera order of the info files each downstream dataset type reads (the
#: converters of VAD and GenAD write VAD's order; Bench2DriveZoo's datasets,
#: mmcv/datasets/B2D_*dataset.py, iterate ``info['sensors']``, which its
#: prepare_B2D.py fills in its ``CAMERAS`` order). A config may state its
#: own as ``camera_order`` (top level or in ``data.train``).
DOWNSTREAM_CAMERA_ORDER: Dict[str, tuple] = {
    'VADCustomNuScenesDataset': VAD_CAMERA_ORDER,
    'GenADCustomNuScenesDataset': VAD_CAMERA_ORDER,
    'B2D_Dataset': B2D_CAMERA_ORDER,  # Bench2DriveZoo's BEVFormer
    'B2D_E2E_Dataset': B2D_CAMERA_ORDER,  # its UniAD
    'B2D_VAD_Dataset': B2D_CAMERA_ORDER,  # its VAD
}

#: Rows that do not change the transferred numbers (only how the downstream
#: trains them): reported as warnings.
SOFT_NAMES = ('frozen_stages', 'norm_eval', 'ffn_dropout')

_BASE_VAR = re.compile(r'\{\{\s*_base_\.([\w\.]+)\s*\}\}')


class DownstreamConfigError(ValueError):
    """A downstream config that cannot be read; the message names it."""


def _merge(base: Mapping, child: Mapping) -> dict:
    """mmcv 1.x's merge: child values win, dicts merge key by key unless
    the child's dict says ``_delete_=True``."""
    out = copy.deepcopy(dict(base))
    for k, v in child.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            v = dict(v)
            if v.pop('_delete_', False):
                out[k] = copy.deepcopy(v)
            else:
                out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _lookup(cfg: Mapping, dotted: str, path: str) -> Any:
    cur: Any = cfg
    for part in dotted.split('.'):
        if not isinstance(cur, Mapping) or part not in cur:
            raise DownstreamConfigError(
                f'{path}: {{{{_base_.{dotted}}}}} is not in its _base_ files')
        cur = cur[part]
    return cur


def load_mmcv1_config(path: str, _seen: Optional[List[str]] = None) -> dict:
    """The variables of an mmcv 1.x config file, ``_base_`` files merged.

    Args:
        path (str): Config file.

    Returns:
        dict: Variable name -> value (``_base_`` removed).

    Raises:
        FileNotFoundError: ``path`` or one of its ``_base_`` files.
        DownstreamConfigError: Not valid Python, failed to run, or a
            ``_base_`` cycle; the file and line are named.
    """
    path = osp.abspath(path)
    seen = list(_seen or [])
    if path in seen:
        raise DownstreamConfigError(
            f'{path}: _base_ cycle: {" -> ".join(seen + [path])}')
    if not osp.isfile(path):
        raise FileNotFoundError(f'config not found: {path}')
    with open(path, encoding='utf-8') as f:
        text = f.read()
    try:
        code = compile(text, path, 'exec')
    except SyntaxError as e:
        raise DownstreamConfigError(
            f'{path}: not valid Python (line {e.lineno}: {e.msg})') from e
    # Read _base_ first: {{_base_.x}} placeholders refer to its values.
    namespace: Dict[str, Any] = {'__file__': path}
    bases: dict = {}
    if '_base_' in text:
        probe: Dict[str, Any] = {}
        try:
            exec(compile(_BASE_VAR.sub('None', text), path, 'exec'), probe)
        except Exception as e:  # noqa: BLE001 - any error of the file
            raise DownstreamConfigError(
                f'{path}: running the config failed ({type(e).__name__}: '
                f'{e})') from e
        base_files = probe.get('_base_') or []
        if isinstance(base_files, str):
            base_files = [base_files]
        for base in base_files:
            bases = _merge(
                bases,
                load_mmcv1_config(
                    osp.join(osp.dirname(path), base), seen + [path]))
        if _BASE_VAR.search(text):
            text = _BASE_VAR.sub(
                lambda m: repr(_lookup(bases, m.group(1), path)), text)
            code = compile(text, path, 'exec')
    try:
        exec(code, namespace)
    except Exception as e:  # noqa: BLE001 - any error of the file
        raise DownstreamConfigError(
            f'{path}: running the config failed ({type(e).__name__}: {e})'
        ) from e
    own = {
        k: v
        for k, v in namespace.items()
        if not k.startswith('__') and k != '_base_'
        and not isinstance(v, (types.ModuleType, types.FunctionType, type))
    }
    return _merge(bases, own)


def _get(cfg: Any, dotted: str, default=None):
    cur = cfg
    for part in dotted.split('.'):
        if not isinstance(cur, Mapping) or part not in cur:
            return default
        cur = cur[part]
    return cur


def _train_pipeline(cfg: Mapping) -> list:
    return list(
        _get(cfg, 'data.train.pipeline') or cfg.get('train_pipeline') or [])


def _step(pipeline: list, step_type: str) -> Optional[Mapping]:
    for step in pipeline:
        if isinstance(step, Mapping) and step.get('type') == step_type:
            return step
    return None


def contract_from_mmcv1_config(cfg: Mapping,
                               path: str = 'config') -> 'OrderedDict':
    """The contract of a VAD-layout downstream config.

    Args:
        cfg (Mapping): From :func:`load_mmcv1_config`.
        path (str): Its file, for messages.

    Returns:
        OrderedDict[str, object]: As :func:`.contract.contract_table`; rows
        the config does not state are None.

    Raises:
        DownstreamConfigError: No ``model`` dict, or a model without the
            BEV encoder's numbers.
    """
    model = cfg.get('model')
    if not isinstance(model, Mapping):
        raise DownstreamConfigError(
            f'{path}: no model dict (not a model config?); top-level names: '
            f'{sorted(cfg)[:12]}')
    try:
        spec = spec_from_model_cfg(model)
    except (KeyError, TypeError, ValueError) as e:
        raise DownstreamConfigError(
            f'{path}: the model has no BEV encoder this tool reads '
            f'(model.pts_bbox_head with bev_h, bev_w and '
            f'transformer.encoder; {type(e).__name__}: {e})') from e
    row = OrderedDict((n, None) for n in CONTRACT_NAMES)
    row.update(
        (k, v) for k, v in contract_table(spec, None).items() if v is not None)
    transformer = _get(model, 'pts_bbox_head.transformer') or {}
    encoder = transformer.get('encoder') or {}
    pc_range = encoder.get('pc_range', cfg.get('point_cloud_range'))
    if pc_range is not None:
        row['point_cloud_range'] = [float(v) for v in pc_range]
    # BEVFormerEncoder's default (VAD, GenAD).
    row['num_points_in_pillar'] = int(encoder.get('num_points_in_pillar', 4))
    neck = model.get('img_neck') or {}
    if 'in_channels' in neck:
        row['fpn_in_channels'] = [int(c) for c in neck['in_channels']]
    row['fpn_add_extra_convs'] = neck.get('add_extra_convs', False)
    pipeline = _train_pipeline(cfg)
    norm = _step(pipeline,
                 'NormalizeMultiviewImage') or cfg.get('img_norm_cfg')
    if isinstance(norm, Mapping) and 'mean' in norm and 'std' in norm:
        # NormalizeMultiviewImage's default is to_rgb=True.
        row['img_norm'] = ImageNorm(
            tuple(float(v) for v in norm['mean']),
            tuple(float(v) for v in norm['std']),
            bool(norm.get('to_rgb', True))).to_meta()
    if pipeline:
        scale_step = _step(pipeline, 'RandomScaleImageMultiViewImage')
        scales = list(scale_step.get('scales', [])) if scale_step else [1.0]
        pad = _step(pipeline, 'PadMultiViewImage') or {}
        if len(scales) == 1 and 'size_divisor' in pad:
            row['img_scale'] = float(scales[0])
            row['img_padded_size'] = list(
                padded_size(float(scales[0]), int(pad['size_divisor'])))
    order = cfg.get('camera_order') or _get(cfg, 'data.train.camera_order')
    if order is None:
        order = DOWNSTREAM_CAMERA_ORDER.get(_get(cfg, 'data.train.type'))
    if order is not None:
        row['camera_order'] = list(order)
    row['use_can_bus'] = bool(transformer.get('use_can_bus', True))
    return row


def soft_rows(model_cfg: Mapping) -> Dict[str, object]:
    """:data:`SOFT_NAMES` of a model config (PAVER or VAD layout)."""
    layer = _get(model_cfg,
                 'pts_bbox_head.transformer.encoder.transformerlayers', {})
    if isinstance(layer, (list, tuple)):
        layer = layer[0] if layer else {}
    return dict(
        frozen_stages=_get(model_cfg, 'img_backbone.frozen_stages'),
        norm_eval=_get(model_cfg, 'img_backbone.norm_eval'),
        ffn_dropout=(layer or {}).get('ffn_dropout'))
