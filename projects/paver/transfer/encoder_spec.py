"""The numbers that fix every transferable key and shape.

:class:`EncoderSpec` holds them; :func:`expected_keys` turns them into the
key -> shape table of the encoder (docs/method.md, section 7);
:func:`spec_from_model_cfg` reads them from a ``model`` config and
:func:`infer_spec` back from the tensor shapes of a checkpoint.

Standard library and numpy (through :class:`BEVGrid`) only.
"""
import re
from collections import OrderedDict
from dataclasses import asdict, dataclass
from typing import Dict, List, Mapping, Optional, Tuple

from ..structures.bev_grid import BEVGrid
from .key_schema import ENCODER_LAYERS, HEAD, TRANSFORMER

Shape = Tuple[int, ...]

# Bottleneck blocks per ResNet stage.
_RESNET_BLOCKS = {50: (3, 4, 6, 3), 101: (3, 4, 23, 3), 152: (3, 8, 36, 3)}
_LAYER_RE = re.compile(r'^' + re.escape(ENCODER_LAYERS) + r'(\d+)\.')


@dataclass(frozen=True)
class EncoderSpec:
    """The numbers that fix every transferable key and shape.

    Args:
        bev_h (int): BEV rows H (LiDAR y).
        bev_w (int): BEV columns W (LiDAR x).
        num_layers (int): BEVFormer encoder layers (3 Tiny, 6 Base).
        num_levels (int): FPN outputs L = spatial cross-attention levels.
        backbone_out_indices (tuple[int]): ResNet stages fed to the FPN.
        depth (int): ResNet depth. Defaults to 50.
        embed_dims (int): Channels C. Defaults to 256.
        ffn_dims (int): FFN hidden width. Defaults to 512.
        num_cams (int): Rows of ``cams_embeds``. Defaults to 6.
        num_feature_levels (int): Rows of ``level_embeds`` (VAD: 4 always).
        num_heads (int): Attention heads. Defaults to 8.
        tsa_points (int): Temporal self-attention points. Defaults to 4.
        tsa_levels (int): Temporal self-attention levels. Defaults to 1.
        bev_queue (int): Temporal queue of the self-attention. Defaults 2.
        sca_points (int): Spatial cross-attention points. Defaults to 8.
        can_bus_dims (int): CAN-bus vector length. Defaults to 18.
        can_bus_norm (bool): LayerNorm at the end of the CAN-bus MLP.
    """
    bev_h: int
    bev_w: int
    num_layers: int
    num_levels: int
    backbone_out_indices: Tuple[int, ...]
    depth: int = 50
    embed_dims: int = 256
    ffn_dims: int = 512
    num_cams: int = 6
    num_feature_levels: int = 4
    num_heads: int = 8
    tsa_points: int = 4
    tsa_levels: int = 1
    bev_queue: int = 2
    sca_points: int = 8
    can_bus_dims: int = 18
    can_bus_norm: bool = True

    def summary(self) -> str:
        """One line: ``200x200 BEV, 6 layers, 4 levels, C3-C5``."""
        stages = ','.join(f'C{i + 2}' for i in self.backbone_out_indices)
        levels = 'level' if self.num_levels == 1 else 'levels'
        return (f'{self.bev_h}x{self.bev_w} BEV, {self.num_layers} encoder '
                f'layers, {self.num_levels} {levels}, ResNet-{self.depth} '
                f'{stages}')

    def to_meta(self) -> Dict[str, object]:
        """Built-in types only (for an export's meta)."""
        meta = asdict(self)
        meta['backbone_out_indices'] = list(self.backbone_out_indices)
        return meta

    @property
    def fpn_in_channels(self) -> Tuple[int, ...]:
        """Input channels of the FPN laterals, one per backbone stage."""
        return tuple(
            resnet_stage_channels(i) for i in self.backbone_out_indices)


def resnet_stage_channels(stage: int) -> int:
    """Output channels of ResNet-50/101/152 stage ``stage`` (0-based)."""
    return 256 * 2**stage


def _bn(prefix: str, channels: int) -> List[Tuple[str, Shape]]:
    return [(prefix + '.weight', (channels, )),
            (prefix + '.bias', (channels, )),
            (prefix + '.running_mean', (channels, )),
            (prefix + '.running_var', (channels, )),
            (prefix + '.num_batches_tracked', ())]


def _linear(prefix: str, out_dims: int,
            in_dims: int) -> List[Tuple[str, Shape]]:
    return [(prefix + '.weight', (out_dims, in_dims)),
            (prefix + '.bias', (out_dims, ))]


def _resnet_keys(depth: int, prefix: str) -> List[Tuple[str, Shape]]:
    """mmdet ResNet (pytorch style, bottlenecks, BN) keys and shapes."""
    if depth not in _RESNET_BLOCKS:
        raise ValueError(f'EncoderSpec: ResNet depth {depth} not supported'
                         f' (expected one of {sorted(_RESNET_BLOCKS)})')
    keys = [(prefix + 'conv1.weight', (64, 3, 7, 7))]
    keys += _bn(prefix + 'bn1', 64)
    inplanes = 64
    for stage, num_blocks in enumerate(_RESNET_BLOCKS[depth]):
        planes = 64 * 2**stage
        for b in range(num_blocks):
            p = f'{prefix}layer{stage + 1}.{b}.'
            cin = inplanes if b == 0 else planes * 4
            keys.append((p + 'conv1.weight', (planes, cin, 1, 1)))
            keys += _bn(p + 'bn1', planes)
            keys.append((p + 'conv2.weight', (planes, planes, 3, 3)))
            keys += _bn(p + 'bn2', planes)
            keys.append((p + 'conv3.weight', (planes * 4, planes, 1, 1)))
            keys += _bn(p + 'bn3', planes * 4)
            if b == 0:
                keys.append(
                    (p + 'downsample.0.weight', (planes * 4, inplanes, 1, 1)))
                keys += _bn(p + 'downsample.1', planes * 4)
        inplanes = planes * 4
    return keys


def expected_keys(spec: EncoderSpec) -> 'OrderedDict[str, Shape]':
    """Every transferable key and its shape, in state-dict order.

    Args:
        spec (EncoderSpec): The encoder's numbers, e.g.
            ``TARGETS[name].spec``.

    Returns:
        OrderedDict[str, tuple[int]]: PAVER/VAD key -> shape.
    """
    c = spec.embed_dims
    keys = _resnet_keys(spec.depth, 'img_backbone.')
    in_channels = spec.fpn_in_channels
    if spec.num_levels < len(in_channels):
        raise ValueError(f'EncoderSpec: {spec.num_levels} FPN outputs for '
                         f'{len(in_channels)} backbone stages')
    for i, cin in enumerate(in_channels):
        keys += [(f'img_neck.lateral_convs.{i}.conv.weight', (c, cin, 1, 1)),
                 (f'img_neck.lateral_convs.{i}.conv.bias', (c, ))]
    # Extra levels are 'on_output' convs (VAD): C -> C, 3x3, stride 2.
    for i in range(spec.num_levels):
        keys += [(f'img_neck.fpn_convs.{i}.conv.weight', (c, c, 3, 3)),
                 (f'img_neck.fpn_convs.{i}.conv.bias', (c, ))]
    keys += [
        (HEAD + 'bev_embedding.weight', (spec.bev_h * spec.bev_w, c)),
        (HEAD + 'positional_encoding.row_embed.weight', (spec.bev_h, c // 2)),
        (HEAD + 'positional_encoding.col_embed.weight', (spec.bev_w, c // 2)),
        (TRANSFORMER + 'level_embeds', (spec.num_feature_levels, c)),
        (TRANSFORMER + 'cams_embeds', (spec.num_cams, c))
    ]
    keys += _linear(TRANSFORMER + 'can_bus_mlp.0', c // 2, spec.can_bus_dims)
    keys += _linear(TRANSFORMER + 'can_bus_mlp.2', c, c // 2)
    if spec.can_bus_norm:
        keys += [(TRANSFORMER + 'can_bus_mlp.norm.weight', (c, )),
                 (TRANSFORMER + 'can_bus_mlp.norm.bias', (c, ))]
    h = spec.num_heads
    tsa_samples = spec.bev_queue * h * spec.tsa_levels * spec.tsa_points
    sca_samples = h * spec.num_levels * spec.sca_points
    for n in range(spec.num_layers):
        p = f'{ENCODER_LAYERS}{n}.'
        tsa = p + 'attentions.0.'
        keys += _linear(tsa + 'sampling_offsets', tsa_samples * 2,
                        c * spec.bev_queue)
        keys += _linear(tsa + 'attention_weights', tsa_samples,
                        c * spec.bev_queue)
        keys += _linear(tsa + 'value_proj', c, c)
        keys += _linear(tsa + 'output_proj', c, c)
        msda = p + 'attentions.1.deformable_attention.'
        keys += _linear(msda + 'sampling_offsets', sca_samples * 2, c)
        keys += _linear(msda + 'attention_weights', sca_samples, c)
        keys += _linear(msda + 'value_proj', c, c)
        keys += _linear(p + 'attentions.1.output_proj', c, c)
        keys += _linear(p + 'ffns.0.layers.0.0', spec.ffn_dims, c)
        keys += _linear(p + 'ffns.0.layers.1', c, spec.ffn_dims)
        for k in range(3):
            keys += [(f'{p}norms.{k}.weight', (c, )),
                     (f'{p}norms.{k}.bias', (c, ))]
    return OrderedDict(keys)


def _get(cfg: Mapping, path: str, default=None):
    cur = cfg
    for part in path.split('.'):
        if not isinstance(cur, Mapping) or part not in cur:
            return default
        cur = cur[part]
    return cur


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
    head = _get(model_cfg, 'pts_bbox_head')
    if head is None:
        raise KeyError('EncoderSpec: model config has no pts_bbox_head')
    enc = _get(head, 'transformer.encoder', {})
    layer = _get(enc, 'transformerlayers', {})
    if isinstance(layer, (list, tuple)):
        layer = layer[0]
    attn = _get(layer, 'attn_cfgs', [{}, {}])
    tsa = attn[0] if len(attn) > 0 else {}
    sca = attn[1] if len(attn) > 1 else {}
    msda = _get(sca, 'deformable_attention', {})
    embed_dims = int(head.get('embed_dims', head.get('in_channels', 256)))
    transformer = _get(head, 'transformer', {})
    if 'bev_grid' in head:  # PAVER's encoder states its grid once
        bev_h, bev_w = BEVGrid.build(head['bev_grid']).bev_hw
    else:  # VAD's head
        bev_h, bev_w = head['bev_h'], head['bev_w']
    return EncoderSpec(
        bev_h=int(bev_h),
        bev_w=int(bev_w),
        num_layers=int(enc['num_layers']),
        num_levels=int(_get(model_cfg, 'img_neck.num_outs')),
        backbone_out_indices=tuple(
            int(i) for i in _get(model_cfg, 'img_backbone.out_indices')),
        depth=int(_get(model_cfg, 'img_backbone.depth', 50)),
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


def infer_spec(shapes: Mapping[str, Shape]) -> Optional[EncoderSpec]:
    """Read the encoder numbers back from tensor shapes.

    Only the size-defining tensors are read (positional encoding, encoder
    layer indices, FPN laterals and outputs); a comparison against
    :func:`expected_keys` of the result then checks every key.

    Args:
        shapes (Mapping[str, tuple[int]]): PAVER/VAD key -> shape, no
            prefix.

    Returns:
        EncoderSpec | None: None if the BEV size cannot be read.
    """
    row = shapes.get(HEAD + 'positional_encoding.row_embed.weight')
    col = shapes.get(HEAD + 'positional_encoding.col_embed.weight')
    bev = shapes.get(HEAD + 'bev_embedding.weight')
    if row is not None and col is not None:
        bev_h, bev_w = int(row[0]), int(col[0])
    elif bev is not None and int(round(bev[0]**0.5))**2 == bev[0]:
        bev_h = bev_w = int(round(bev[0]**0.5))  # square guess
    else:
        return None
    layers = {int(m.group(1)) for m in map(_LAYER_RE.match, shapes) if m}
    num_layers = max(layers) + 1 if layers else 0
    laterals = sorted(
        (int(k.split('.')[2]), s) for k, s in shapes.items()
        if k.startswith('img_neck.lateral_convs.') and k.endswith('.weight'))
    channel_to_stage = {resnet_stage_channels(i): i for i in range(4)}
    out_indices = tuple(
        channel_to_stage.get(int(s[1]), -1) for _, s in laterals)
    fpn_outs = {
        int(k.split('.')[2])
        for k in shapes if k.startswith('img_neck.fpn_convs.')
    }
    num_levels = max(fpn_outs) + 1 if fpn_outs else len(out_indices)
    embed_dims = int(bev[1]) if bev is not None else 256
    kwargs = {}
    lvl = shapes.get(TRANSFORMER + 'level_embeds')
    if lvl is not None:
        kwargs['num_feature_levels'] = int(lvl[0])
    cams = shapes.get(TRANSFORMER + 'cams_embeds')
    if cams is not None:
        kwargs['num_cams'] = int(cams[0])
    ffn = shapes.get(f'{ENCODER_LAYERS}0.ffns.0.layers.0.0.weight')
    if ffn is not None:
        kwargs['ffn_dims'] = int(ffn[0])
    if TRANSFORMER + 'can_bus_mlp.0.weight' in shapes:
        kwargs['can_bus_norm'] = (
            TRANSFORMER + 'can_bus_mlp.norm.weight' in shapes)
    depth = 50
    for d, blocks in sorted(_RESNET_BLOCKS.items()):
        if f'img_backbone.layer3.{blocks[2] - 1}.conv1.weight' in shapes:
            depth = d
    return EncoderSpec(
        bev_h=bev_h,
        bev_w=bev_w,
        num_layers=num_layers,
        num_levels=num_levels,
        backbone_out_indices=out_indices,
        depth=depth,
        embed_dims=embed_dims,
        **kwargs)
