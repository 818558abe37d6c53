"""What must agree between the pretraining and the downstream model beyond
the keys and shapes (docs/method.md, sections 6, 7 and 9), and the two
config readers that fill it in: :func:`contract_table` builds the flat
table from an :class:`.encoder_keys.EncoderSpec` and an
:class:`InputContract`; :func:`contract_from_paver_config` reads it from a
PAVER pretraining config (an export stores it in ``meta['contract']``),
:func:`contract_from_mmcv1_config` from a downstream's mmcv-1.x config;
:func:`compare_contracts` names the rows that differ. Standard library
only.
"""
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Tuple

from ..structures.bev_grid import BEVGrid
from ..structures.conventions import B2D_CAMERA_ORDER, VAD_CAMERA_ORDER
from .encoder_keys import EncoderSpec

#: Raw camera image size (W, H) of nuScenes (and Bench2Drive), pixels.
CAMERA_IMAGE_SIZE: Tuple[int, int] = (1600, 900)

#: Camera order of the info files each dataset type reads: PAVER's two, and
#: the downstream ones (VAD's and GenAD's converters write VAD's order;
#: Bench2DriveZoo's datasets, mmcv/datasets/B2D_*dataset.py, iterate
#: ``info['sensors']``, which its prepare_B2D.py fills in its ``CAMERAS``
#: order).
DATASET_CAMERA_ORDER: Dict[str, Tuple[str, ...]] = {
    'PaverNuScenesDataset': VAD_CAMERA_ORDER,
    'PaverB2DDataset': B2D_CAMERA_ORDER,
    'VADCustomNuScenesDataset': VAD_CAMERA_ORDER,
    'GenADCustomNuScenesDataset': VAD_CAMERA_ORDER,
    'B2D_Dataset': B2D_CAMERA_ORDER,  # Bench2DriveZoo's BEVFormer
    'B2D_E2E_Dataset': B2D_CAMERA_ORDER,  # its UniAD
    'B2D_VAD_Dataset': B2D_CAMERA_ORDER,  # its VAD
}

#: Rows of the contract table, in print order.
CONTRACT_NAMES: Tuple[str, ...] = ('bev_h', 'bev_w', 'point_cloud_range',
                                   'num_layers', 'embed_dims', 'ffn_dims',
                                   'num_levels', 'sca_points', 'tsa_levels',
                                   'tsa_points', 'num_points_in_pillar',
                                   'backbone_depth', 'backbone_out_indices',
                                   'fpn_in_channels', 'fpn_num_outs',
                                   'fpn_add_extra_convs', 'img_norm',
                                   'img_scale', 'img_padded_size', 'num_cams',
                                   'camera_order', 'use_can_bus')

#: Rows that do not change the transferred numbers (only how the downstream
#: trains them): reported as warnings.
SOFT_NAMES = ('frozen_stages', 'norm_eval', 'ffn_dropout')


class DownstreamConfigError(ValueError):
    """A downstream config that cannot be read; the message names it."""


def get_field(cfg: Any, path: str, default=None):
    """``cfg[a][b]...`` for ``path='a.b...'``, ``default`` where a level is
    missing or not a mapping."""
    cur = cfg
    for part in path.split('.'):
        if not isinstance(cur, Mapping) or part not in cur:
            return default
        cur = cur[part]
    return cur


@dataclass(frozen=True)
class ImageNorm:
    """Camera image normalisation of BGR-loaded images:
    ``((img[..., ::-1] if to_rgb else img) - mean) / std`` per channel.

    Args:
        mean (tuple[float]): 3 channel means, in the channel order after
            the optional BGR -> RGB conversion.
        std (tuple[float]): 3 channel standard deviations.
        to_rgb (bool): Convert BGR (as loaded) to RGB first.
    """
    mean: Tuple[float, float, float]
    std: Tuple[float, float, float]
    to_rgb: bool

    def to_meta(self) -> Dict[str, object]:
        """Built-in types only."""
        return dict(
            mean=[float(v) for v in self.mean],
            std=[float(v) for v in self.std],
            to_rgb=self.to_rgb)


#: The method's normalisation (and VAD's released weights'): BGR, std 1.
BGR_STD1 = ImageNorm(
    mean=(103.530, 116.280, 123.675), std=(1.0, 1.0, 1.0), to_rgb=False)
#: ImageNet RGB, as hustvl/VAD's configs at HEAD and GenAD's config set it.
IMAGENET_RGB = ImageNorm(
    mean=(123.675, 116.28, 103.53), std=(58.395, 57.12, 57.375), to_rgb=True)


@dataclass(frozen=True)
class InputContract:
    """What the encoder's inputs must be, beyond its tensors.

    Args:
        point_cloud_range (tuple[float]): ``(x_min, y_min, z_min, x_max,
            y_max, z_max)``, LiDAR frame, metres: where the BEV queries
            and pillar points lie.
        img_norm (ImageNorm): Camera image normalisation.
        img_scale (float): Resize factor of the raw camera images.
        img_size_divisor (int): Padding multiple after the resize.
        num_points_in_pillar (int): Heights sampled per BEV query.
        fpn_add_extra_convs (str | bool): mmdet FPN ``add_extra_convs``.
        camera_order (tuple[str]): Order of the cameras fed in (the rows
            of ``cams_embeds``).
        use_can_bus (bool): Whether the CAN-bus MLP feeds the queries.
    """
    point_cloud_range: Tuple[float, ...]
    img_norm: ImageNorm
    img_scale: float
    img_size_divisor: int = 32
    num_points_in_pillar: int = 4
    fpn_add_extra_convs: object = 'on_output'
    camera_order: Tuple[str, ...] = VAD_CAMERA_ORDER
    use_can_bus: bool = True


def padded_size(
        scale: float,
        size_divisor: int,
        image_size: Tuple[int, int] = CAMERA_IMAGE_SIZE) -> Tuple[int, int]:
    """(W, H) after resizing by ``scale`` (truncated to whole pixels, as
    VAD's ``RandomScaleImageMultiViewImage``) and padding to a multiple of
    ``size_divisor``: 0.4 -> (640, 384), 0.8 -> (1280, 736)."""
    return tuple(
        int(math.ceil(int(v * scale) / size_divisor) * size_divisor)
        for v in image_size)


def contract_table(spec: EncoderSpec,
                   inputs: Optional[InputContract]) -> 'OrderedDict':
    """The flat contract, built-in values only (JSON- and meta-safe).

    Args:
        spec (EncoderSpec): The encoder numbers.
        inputs (InputContract, optional): The input numbers; their rows
            are None (unknown) when not given.

    Returns:
        OrderedDict[str, object]: One value per :data:`CONTRACT_NAMES`.
    """
    row = OrderedDict((n, None) for n in CONTRACT_NAMES)
    row.update(
        bev_h=spec.bev_h,
        bev_w=spec.bev_w,
        num_layers=spec.num_layers,
        embed_dims=spec.embed_dims,
        ffn_dims=spec.ffn_dims,
        num_levels=spec.num_levels,
        sca_points=spec.sca_points,
        tsa_levels=spec.tsa_levels,
        tsa_points=spec.tsa_points,
        backbone_depth=spec.depth,
        backbone_out_indices=list(spec.backbone_out_indices),
        fpn_in_channels=list(spec.fpn_in_channels),
        fpn_num_outs=spec.num_levels,
        num_cams=spec.num_cams)
    if inputs is not None:
        row.update(
            point_cloud_range=[float(v) for v in inputs.point_cloud_range],
            num_points_in_pillar=inputs.num_points_in_pillar,
            fpn_add_extra_convs=inputs.fpn_add_extra_convs,
            img_norm=inputs.img_norm.to_meta(),
            img_scale=float(inputs.img_scale),
            img_padded_size=list(
                padded_size(inputs.img_scale, inputs.img_size_divisor)),
            camera_order=list(inputs.camera_order),
            use_can_bus=bool(inputs.use_can_bus))
    return row


def spec_from_model_cfg(model_cfg: Mapping) -> EncoderSpec:
    """The encoder numbers read from a PAVER (or VAD) ``model`` config.

    Args:
        model_cfg (Mapping): The ``model`` dict of a config, with
            ``img_backbone``, ``img_neck`` and ``pts_bbox_head`` (whose
            grid is PAVER's ``bev_grid`` or VAD's ``bev_h``/``bev_w``).

    Returns:
        EncoderSpec: Spec whose :func:`expected_keys` the built model has.

    Raises:
        KeyError: The config has no ``pts_bbox_head``.
    """
    head = get_field(model_cfg, 'pts_bbox_head')
    if head is None:
        raise KeyError('EncoderSpec: model config has no pts_bbox_head')
    enc = get_field(head, 'transformer.encoder', {})
    layer = get_field(enc, 'transformerlayers', {})
    if isinstance(layer, (list, tuple)):
        layer = layer[0]
    attn = get_field(layer, 'attn_cfgs', [{}, {}])
    tsa = attn[0] if len(attn) > 0 else {}
    sca = attn[1] if len(attn) > 1 else {}
    msda = get_field(sca, 'deformable_attention', {})
    embed_dims = int(head.get('embed_dims', head.get('in_channels', 256)))
    transformer = get_field(head, 'transformer', {})
    if 'bev_grid' in head:  # PAVER's encoder states its grid once
        bev_h, bev_w = BEVGrid.build(head['bev_grid']).bev_hw
    else:  # VAD's head
        bev_h, bev_w = head['bev_h'], head['bev_w']
    return EncoderSpec(
        bev_h=int(bev_h),
        bev_w=int(bev_w),
        num_layers=int(enc['num_layers']),
        num_levels=int(get_field(model_cfg, 'img_neck.num_outs')),
        backbone_out_indices=tuple(
            int(i) for i in get_field(model_cfg, 'img_backbone.out_indices')),
        depth=int(get_field(model_cfg, 'img_backbone.depth', 50)),
        embed_dims=embed_dims,
        ffn_dims=int(layer.get('feedforward_channels', 2 * embed_dims)),
        num_cams=int(transformer.get('num_cams', 6)),
        num_feature_levels=int(transformer.get('num_feature_levels', 4)),
        num_heads=int(msda.get('num_heads', 8)),
        tsa_points=int(tsa.get('num_points', 4)),
        tsa_levels=int(tsa.get('num_levels', 1)),
        bev_queue=int(tsa.get('num_bev_queue', 2)),
        sca_points=int(msda.get('num_points', 8)),
        can_bus_norm=bool(transformer.get('can_bus_norm', True)))


def _first_step(pipelines: List[Any], step_type: str) -> Optional[Mapping]:
    """First step of ``step_type`` in the first of ``pipelines`` (lists of
    step dicts, or None) that has one."""
    for steps in pipelines:
        for step in steps or ():
            if isinstance(step, Mapping) and step.get('type') == step_type:
                return step
    return None


def contract_from_paver_config(cfg: Mapping) -> 'OrderedDict':
    """The contract of a PAVER pretraining config.

    Reads the model (encoder numbers, ``bev_grid``, FPN, CAN bus, pillar
    points), the data preprocessor (normalisation), the
    ``PaverMultiViewScalePad`` step (scale, or the dataset's ``img_scale``
    where the step leaves it None; padding) and the dataset type (camera
    order). Rows it cannot read are None.

    Args:
        cfg (Mapping): The full config (e.g. ``mmengine.Config``, or the
            dict of the config text an mmengine checkpoint stores).

    Returns:
        OrderedDict[str, object]: As :func:`contract_table`.
    """
    model = get_field(cfg, 'model') or {}
    try:
        spec = spec_from_model_cfg(model)
    except (KeyError, TypeError, ValueError):
        spec = None
    row = (
        contract_table(spec, None) if spec is not None else OrderedDict(
            (n, None) for n in CONTRACT_NAMES))
    grid = get_field(model, 'pts_bbox_head.bev_grid')
    if isinstance(grid, Mapping) and 'point_cloud_range' in grid:
        row['point_cloud_range'] = [
            float(v) for v in grid['point_cloud_range']
        ]
    encoder = get_field(model, 'pts_bbox_head.transformer.encoder') or {}
    if 'num_points_in_pillar' in encoder:
        row['num_points_in_pillar'] = int(encoder['num_points_in_pillar'])
    neck = get_field(model, 'img_neck') or {}
    if 'in_channels' in neck:
        row['fpn_in_channels'] = [int(c) for c in neck['in_channels']]
    if 'add_extra_convs' in neck:
        row['fpn_add_extra_convs'] = neck['add_extra_convs']
    pre = get_field(model, 'data_preprocessor') or {}
    if pre.get('mean') is not None and pre.get('std') is not None:
        row['img_norm'] = ImageNorm(
            tuple(float(v) for v in pre['mean']),
            tuple(float(v) for v in pre['std']),
            bool(pre.get('bgr_to_rgb', False))).to_meta()
    scale_pad = _first_step([
        get_field(cfg, path)
        for path in ('train_dataloader.dataset.pipeline', 'train_pipeline',
                     'test_dataloader.dataset.pipeline', 'test_pipeline')
    ], 'PaverMultiViewScalePad')
    scale = None if scale_pad is None else scale_pad.get('scale')
    if scale_pad is not None and scale is None:
        # The step leaves its scale to the dataset (PaverBaseDataset).
        scale = get_field(cfg, 'train_dataloader.dataset.img_scale')
    if scale is not None:
        scale = float(scale)
        row['img_scale'] = scale
        row['img_padded_size'] = list(
            padded_size(scale, int(scale_pad.get('size_divisor', 32))))
    dataset_type = get_field(cfg, 'train_dataloader.dataset.type')
    if dataset_type in DATASET_CAMERA_ORDER:
        row['camera_order'] = list(DATASET_CAMERA_ORDER[dataset_type])
    transformer = get_field(model, 'pts_bbox_head.transformer') or {}
    if 'use_can_bus' in transformer:
        row['use_can_bus'] = bool(transformer['use_can_bus'])
    return row


def contract_from_mmcv1_config(cfg: Mapping,
                               path: str = 'config') -> 'OrderedDict':
    """The contract of a VAD-layout downstream config.

    Args:
        cfg (Mapping): From :func:`.downstream_check.load_mmcv1_config`.
        path (str): Its file, for messages.

    Returns:
        OrderedDict[str, object]: As :func:`contract_table`; rows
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
    row = contract_table(spec, None)
    transformer = get_field(model, 'pts_bbox_head.transformer') or {}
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
    pipeline = list(
        get_field(cfg, 'data.train.pipeline') or cfg.get('train_pipeline')
        or [])
    norm = _first_step([pipeline],
                       'NormalizeMultiviewImage') or cfg.get('img_norm_cfg')
    if isinstance(norm, Mapping) and 'mean' in norm and 'std' in norm:
        # NormalizeMultiviewImage's default is to_rgb=True.
        row['img_norm'] = ImageNorm(
            tuple(float(v) for v in norm['mean']),
            tuple(float(v) for v in norm['std']),
            bool(norm.get('to_rgb', True))).to_meta()
    if pipeline:
        scale_step = _first_step([pipeline], 'RandomScaleImageMultiViewImage')
        scales = list(scale_step.get('scales', [])) if scale_step else [1.0]
        pad = _first_step([pipeline], 'PadMultiViewImage') or {}
        if len(scales) == 1 and 'size_divisor' in pad:
            row['img_scale'] = float(scales[0])
            row['img_padded_size'] = list(
                padded_size(float(scales[0]), int(pad['size_divisor'])))
    order = cfg.get('camera_order') or get_field(cfg,
                                                 'data.train.camera_order')
    if order is None:
        order = DATASET_CAMERA_ORDER.get(get_field(cfg, 'data.train.type'))
    if order is not None:
        row['camera_order'] = list(order)
    row['use_can_bus'] = bool(transformer.get('use_can_bus', True))
    return row


def soft_rows(model_cfg: Mapping) -> Dict[str, object]:
    """:data:`SOFT_NAMES` of a model config (PAVER or VAD layout)."""
    layer = get_field(model_cfg,
                      'pts_bbox_head.transformer.encoder.transformerlayers',
                      {})
    if isinstance(layer, (list, tuple)):
        layer = layer[0] if layer else {}
    return dict(
        frozen_stages=get_field(model_cfg, 'img_backbone.frozen_stages'),
        norm_eval=get_field(model_cfg, 'img_backbone.norm_eval'),
        ffn_dropout=(layer or {}).get('ffn_dropout'))


def _same(a: Any, b: Any) -> bool:
    """Equal, with floats equal to 1e-6 relative (config texts round)."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if (isinstance(a, (int, float)) and isinstance(b, (int, float))
            and not isinstance(a, bool) and not isinstance(b, bool)):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)
    return a == b


def compare_contracts(have: Mapping[str, Any],
                      want: Mapping[str, Any]) -> Dict[str, List[str]]:
    """Rows that differ and rows that cannot be checked.

    Args:
        have (Mapping): The pretrained encoder's contract.
        want (Mapping): The downstream's contract.

    Returns:
        dict: ``mismatched`` and ``unknown`` (a side is None) row names,
        in :data:`CONTRACT_NAMES` order.
    """
    out = dict(mismatched=[], unknown=[])
    for name in CONTRACT_NAMES:
        a, b = have.get(name), want.get(name)
        if a is None or b is None:
            out['unknown'].append(name)
        elif not _same(a, b):
            out['mismatched'].append(name)
    return out
