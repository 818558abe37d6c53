"""What must agree between the pretraining and the downstream model, beyond
the keys and shapes (docs/method.md, sections 6, 7 and 9).

Two encoders with identical tensors can still mean different things: the
same ``bev_embedding.weight`` [10000, 256] fits a 100 x 100 grid over 60 m
and over 102.4 m, and an encoder pretrained on BGR images with std 1 sees
ImageNet-RGB inputs scaled by about 58 with swapped channels. The contract
is the flat table of every such number: the encoder's
(:class:`EncoderSpec`) and its inputs' (:class:`InputContract`).
:func:`contract_table` builds it, :func:`contract_from_paver_config` reads
it from a PAVER pretraining config (an export stores it in
``meta['contract']``) and :func:`compare_contracts` names the rows that
differ.

Standard library only.
"""
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Tuple

from ..structures.conventions import B2D_CAMERA_ORDER, VAD_CAMERA_ORDER
from .encoder_spec import EncoderSpec, spec_from_model_cfg

#: Raw camera image size (W, H) of nuScenes (and Bench2Drive), pixels.
CAMERA_IMAGE_SIZE: Tuple[int, int] = (1600, 900)

#: Camera order of the info files each PAVER dataset type reads.
DATASET_CAMERA_ORDER: Dict[str, Tuple[str, ...]] = {
    'PaverNuScenesDataset': VAD_CAMERA_ORDER,
    'PaverB2DDataset': B2D_CAMERA_ORDER,
}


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


#: Rows of the contract table in print order, with what each means.
CONTRACT_FIELDS: Tuple[Tuple[str, str], ...] = (
    ('bev_h', 'BEV rows (y)'),
    ('bev_w', 'BEV columns (x)'),
    ('point_cloud_range', 'x/y/z range, LiDAR frame, m'),
    ('num_layers', 'encoder layers'),
    ('embed_dims', 'embedding channels'),
    ('ffn_dims', 'FFN hidden width'),
    ('num_levels', 'spatial cross-attention levels'),
    ('sca_points', 'spatial cross-attention points'),
    ('tsa_levels', 'temporal self-attention levels'),
    ('tsa_points', 'temporal self-attention points'),
    ('num_points_in_pillar', 'points per pillar'),
    ('backbone_depth', 'ResNet depth'),
    ('backbone_out_indices', 'ResNet out_indices'),
    ('fpn_in_channels', 'FPN in_channels'),
    ('fpn_num_outs', 'FPN num_outs'),
    ('fpn_add_extra_convs', 'FPN add_extra_convs'),
    ('img_norm', 'image normalisation (mean, std, to_rgb)'),
    ('img_scale', 'image scale'),
    ('img_padded_size', 'padded image size (W, H)'),
    ('num_cams', 'cameras'),
    ('camera_order', 'camera order'),
    ('use_can_bus', 'CAN bus into the BEV queries'),
)
CONTRACT_NAMES: Tuple[str, ...] = tuple(n for n, _ in CONTRACT_FIELDS)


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


def _get(cfg: Any, path: str, default=None):
    cur = cfg
    for part in path.split('.'):
        if not isinstance(cur, Mapping) or part not in cur:
            return default
        cur = cur[part]
    return cur


def _pipeline_step(cfg: Mapping, step_type: str) -> Optional[Mapping]:
    """First step of ``step_type`` in the train (then test) pipeline."""
    for path in ('train_dataloader.dataset.pipeline', 'train_pipeline',
                 'test_dataloader.dataset.pipeline', 'test_pipeline'):
        for step in _get(cfg, path) or ():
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
    model = _get(cfg, 'model') or {}
    try:
        spec = spec_from_model_cfg(model)
    except (KeyError, TypeError, ValueError):
        spec = None
    row = OrderedDict((n, None) for n in CONTRACT_NAMES)
    if spec is not None:
        row.update((k, v) for k, v in contract_table(spec, None).items()
                   if v is not None)
    grid = _get(model, 'pts_bbox_head.bev_grid')
    if isinstance(grid, Mapping) and 'point_cloud_range' in grid:
        row['point_cloud_range'] = [
            float(v) for v in grid['point_cloud_range']
        ]
    encoder = _get(model, 'pts_bbox_head.transformer.encoder') or {}
    if 'num_points_in_pillar' in encoder:
        row['num_points_in_pillar'] = int(encoder['num_points_in_pillar'])
    neck = _get(model, 'img_neck') or {}
    if 'in_channels' in neck:
        row['fpn_in_channels'] = [int(c) for c in neck['in_channels']]
    if 'add_extra_convs' in neck:
        row['fpn_add_extra_convs'] = neck['add_extra_convs']
    pre = _get(model, 'data_preprocessor') or {}
    if pre.get('mean') is not None and pre.get('std') is not None:
        row['img_norm'] = ImageNorm(
            tuple(float(v) for v in pre['mean']),
            tuple(float(v) for v in pre['std']),
            bool(pre.get('bgr_to_rgb', False))).to_meta()
    scale_pad = _pipeline_step(cfg, 'PaverMultiViewScalePad')
    scale = None if scale_pad is None else scale_pad.get('scale')
    if scale_pad is not None and scale is None:
        # The step leaves its scale to the dataset (PaverBaseDataset).
        scale = _get(cfg, 'train_dataloader.dataset.img_scale')
    if scale is not None:
        scale = float(scale)
        row['img_scale'] = scale
        row['img_padded_size'] = list(
            padded_size(scale, int(scale_pad.get('size_divisor', 32))))
    dataset_type = _get(cfg, 'train_dataloader.dataset.type')
    if dataset_type in DATASET_CAMERA_ORDER:
        row['camera_order'] = list(DATASET_CAMERA_ORDER[dataset_type])
    transformer = _get(model, 'pts_bbox_head.transformer') or {}
    if 'use_can_bus' in transformer:
        row['use_can_bus'] = bool(transformer['use_can_bus'])
    return row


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
