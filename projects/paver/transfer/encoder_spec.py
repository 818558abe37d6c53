"""The transferable encoder keys (SPEC section 7): one source of truth.

The export tool, the ``PaverPretrained`` initialiser and the inspect tool
all read this module, so "what is the encoder" is decided in one place.

Names are VAD's (hustvl/VAD, mmcv 1.x), which are also the names of
:class:`PaverPretrainDetector`'s state dict: ``img_backbone.*`` (mmdet
ResNet, BN running statistics included), ``img_neck.*`` (mmdet FPN),
``pts_bbox_head.{bev_embedding, positional_encoding}.*`` and
``pts_bbox_head.transformer.{level_embeds, cams_embeds, can_bus_mlp,
encoder}.*``. Everything else (PAVER head, VAD's decoders, map decoder,
reference points, task branches, motion/planning modules) never transfers.

This module needs only the standard library (and torch, imported lazily by
:func:`read_checkpoint`) so the tools can run where mmcv/mmdet3d are not
installed.
"""
import re
from collections import OrderedDict
from dataclasses import asdict, dataclass
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

Shape = Tuple[int, ...]

HEAD = 'pts_bbox_head.'
TRANSFORMER = HEAD + 'transformer.'
ENCODER_LAYERS = TRANSFORMER + 'encoder.layers.'

# (group, key prefix) in table order; a key belongs to the first group whose
# prefix it starts with. ``level_embeds``/``cams_embeds`` are whole names.
GROUPS: Tuple[Tuple[str, str], ...] = (
    ('img_backbone', 'img_backbone.'),
    ('img_neck', 'img_neck.'),
    ('bev_embedding', HEAD + 'bev_embedding.'),
    ('positional_encoding', HEAD + 'positional_encoding.'),
    ('level_embeds', TRANSFORMER + 'level_embeds'),
    ('cams_embeds', TRANSFORMER + 'cams_embeds'),
    ('can_bus_mlp', TRANSFORMER + 'can_bus_mlp.'),
    ('encoder', TRANSFORMER + 'encoder.'),
)
GROUP_NAMES: Tuple[str, ...] = tuple(g for g, _ in GROUPS)

# Rows of ``cams_embeds`` (VAD's camera order).
CAMERA_ORDER: Tuple[str, ...] = ('CAM_FRONT', 'CAM_FRONT_RIGHT',
                                 'CAM_FRONT_LEFT', 'CAM_BACK',
                                 'CAM_BACK_LEFT', 'CAM_BACK_RIGHT')

# ``meta['format']`` of a file written by tools/export_encoder.py.
EXPORT_FORMAT = 'paver-encoder-export'
EXPORT_FORMAT_VERSION = 1
# Top-level module of the pretraining-only PAVER head.
PAVER_HEAD_PREFIX = 'paver_head.'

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


TARGETS: Dict[str, EncoderSpec] = {
    # hustvl/VAD projects/configs/VAD/VAD_tiny_e2e.py
    'vad-tiny': EncoderSpec(bev_h=100, bev_w=100, num_layers=3, num_levels=1,
                            backbone_out_indices=(3, )),
    # hustvl/VAD projects/configs/VAD/VAD_base_e2e.py
    'vad-base': EncoderSpec(bev_h=200, bev_w=200, num_layers=6, num_levels=4,
                            backbone_out_indices=(1, 2, 3)),
}


def group_of(key: str) -> Optional[str]:
    """Group of a transferable key (VAD name), None if it never transfers."""
    for group, prefix in GROUPS:
        if prefix.endswith('.'):
            if key.startswith(prefix):
                return group
        elif key == prefix or key.startswith(prefix + '.'):
            return group
    return None


def is_transferable(key: str) -> bool:
    """Whether a (VAD-named, unprefixed) key belongs to the encoder."""
    return group_of(key) is not None


def strip_module_prefix(state_dict: Mapping[str, object]) -> 'OrderedDict':
    """Drop the ``module.`` prefix that DDP-saved checkpoints carry."""
    out = OrderedDict()
    for k, v in state_dict.items():
        out[k[len('module.'):] if k.startswith('module.') else k] = v
    return out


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
        raise ValueError(f'transfer_keys: ResNet depth {depth} not supported'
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
                keys.append((p + 'downsample.0.weight',
                             (planes * 4, inplanes, 1, 1)))
                keys += _bn(p + 'downsample.1', planes * 4)
        inplanes = planes * 4
    return keys


def resnet_stage_channels(stage: int) -> int:
    """Output channels of ResNet-50/101/152 stage ``stage`` (0-based)."""
    return 256 * 2**stage


def expected_keys(spec: EncoderSpec) -> 'OrderedDict[str, Shape]':
    """Every transferable key and its shape, in state-dict order.

    Args:
        spec (EncoderSpec): The encoder's numbers, e.g. ``TARGETS[name]``.

    Returns:
        OrderedDict[str, tuple[int]]: VAD key -> shape.
    """
    c = spec.embed_dims
    keys = _resnet_keys(spec.depth, 'img_backbone.')
    in_channels = [resnet_stage_channels(i) for i in spec.backbone_out_indices]
    if spec.num_levels < len(in_channels):
        raise ValueError(f'transfer_keys: {spec.num_levels} FPN outputs for '
                         f'{len(in_channels)} backbone stages')
    for i, cin in enumerate(in_channels):
        keys += [(f'img_neck.lateral_convs.{i}.conv.weight', (c, cin, 1, 1)),
                 (f'img_neck.lateral_convs.{i}.conv.bias', (c, ))]
    # Extra levels are 'on_output' convs (VAD): C -> C, 3x3, stride 2.
    for i in range(spec.num_levels):
        keys += [(f'img_neck.fpn_convs.{i}.conv.weight', (c, c, 3, 3)),
                 (f'img_neck.fpn_convs.{i}.conv.bias', (c, ))]
    keys += [(HEAD + 'bev_embedding.weight', (spec.bev_h * spec.bev_w, c)),
             (HEAD + 'positional_encoding.row_embed.weight',
              (spec.bev_h, c // 2)),
             (HEAD + 'positional_encoding.col_embed.weight',
              (spec.bev_w, c // 2)),
             (TRANSFORMER + 'level_embeds', (spec.num_feature_levels, c)),
             (TRANSFORMER + 'cams_embeds', (spec.num_cams, c))]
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
            ``img_backbone``, ``img_neck`` and ``pts_bbox_head``.

    Returns:
        EncoderSpec: Spec whose :func:`expected_keys` the built model has.
    """
    head = _get(model_cfg, 'pts_bbox_head')
    if head is None:
        raise KeyError('transfer_keys: model config has no pts_bbox_head')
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
    return EncoderSpec(
        bev_h=int(head['bev_h']),
        bev_w=int(head['bev_w']),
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
    layer indices, FPN laterals and outputs); :func:`compare` then checks
    every key against :func:`expected_keys` of the result.

    Args:
        shapes (Mapping[str, tuple[int]]): VAD key -> shape, no prefix.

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
    depth = 50
    for d, blocks in sorted(_RESNET_BLOCKS.items()):
        if f'img_backbone.layer3.{blocks[2] - 1}.conv1.weight' in shapes:
            depth = d
    return EncoderSpec(bev_h=bev_h, bev_w=bev_w, num_layers=num_layers,
                       num_levels=num_levels,
                       backbone_out_indices=out_indices, depth=depth,
                       embed_dims=embed_dims, **kwargs)


def target_of(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Name in :data:`TARGETS` whose spec equals ``spec``, else None."""
    for name, target in TARGETS.items():
        if spec == target:
            return name
    return None


def closest_target(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Target with the same BEV size (then the same levels), else None.

    A damaged checkpoint (a layer removed) still has its BEV size, so it is
    compared against the target it was meant to be.
    """
    if spec is None:
        return None
    exact = target_of(spec)
    if exact is not None:
        return exact
    same_bev = [n for n, t in TARGETS.items()
                if (t.bev_h, t.bev_w) == (spec.bev_h, spec.bev_w)]
    if len(same_bev) == 1:
        return same_bev[0]
    same_levels = [n for n, t in TARGETS.items()
                   if t.num_levels == spec.num_levels]
    return same_levels[0] if len(same_levels) == 1 else None


def compare(shapes: Mapping[str, Shape], expected: Mapping[str, Shape]
            ) -> Dict[str, List[Tuple[str, object]]]:
    """Key-by-key, shape-by-shape comparison of transferable keys.

    Args:
        shapes (Mapping[str, tuple[int]]): Found key -> shape (only the
            transferable keys are considered).
        expected (Mapping[str, tuple[int]]): From :func:`expected_keys`.

    Returns:
        dict: ``missing`` [(key, expected shape)], ``unexpected`` [(key,
        shape)], ``mismatched`` [(key, (found, expected))], ``matched``
        [(key, shape)].
    """
    found = {k: tuple(s) for k, s in shapes.items() if is_transferable(k)}
    out = dict(missing=[], unexpected=[], mismatched=[], matched=[])
    for k, shape in expected.items():
        if k not in found:
            out['missing'].append((k, tuple(shape)))
        elif found[k] != tuple(shape):
            out['mismatched'].append((k, (found[k], tuple(shape))))
        else:
            out['matched'].append((k, tuple(shape)))
    out['unexpected'] = [(k, s) for k, s in found.items() if k not in expected]
    return out


def group_table(items: Iterable[Tuple[str, Sequence[int]]]
                ) -> 'OrderedDict[str, Tuple[int, int]]':
    """Tensors and elements per group, groups in :data:`GROUPS` order.

    Args:
        items (Iterable[tuple[str, tuple[int]]]): (key, shape) pairs; keys
            outside every group are counted under ``other``.

    Returns:
        OrderedDict[str, tuple[int, int]]: group -> (tensors, elements).
    """
    table = OrderedDict((g, [0, 0]) for g in GROUP_NAMES + ('other', ))
    for key, shape in items:
        numel = 1
        for d in shape:
            numel *= int(d)
        row = table[group_of(key) or 'other']
        row[0] += 1
        row[1] += numel
    return OrderedDict((g, (n, p)) for g, (n, p) in table.items()
                       if n or g != 'other')


def format_table(table: Mapping[str, Tuple[int, int]],
                 title: str = 'group') -> str:
    """Fixed-width text table with a total row."""
    width = max([len(title), len('total')] + [len(g) for g in table])
    lines = [f'{title:<{width}}  {"tensors":>8}  {"parameters":>12}',
             '-' * (width + 24)]
    tot_n = tot_p = 0
    for g, (n, p) in table.items():
        lines.append(f'{g:<{width}}  {n:>8d}  {p:>12,d}')
        tot_n += n
        tot_p += p
    lines.append('-' * (width + 24))
    lines.append(f'{"total":<{width}}  {tot_n:>8d}  {tot_p:>12,d}')
    return '\n'.join(lines)


def format_problems(problems: Mapping[str, Sequence[Tuple[str, object]]],
                    limit: int = 20) -> str:
    """Human list of missing / unexpected / mismatched keys with shapes."""
    lines = []
    for kind in ('missing', 'unexpected', 'mismatched', 'non_finite'):
        entries = problems.get(kind) or []
        if not entries:
            continue
        lines.append(f'{len(entries)} {kind.replace("_", "-")} key(s):')
        for key, info in list(entries)[:limit]:
            if kind == 'mismatched':
                got, want = info
                lines.append(f'  {key}: shape {list(got)}, expected '
                             f'{list(want)}')
            elif kind == 'non_finite':
                lines.append(f'  {key}: {info}')
            else:
                lines.append(f'  {key}: shape {list(info)}')
        if len(entries) > limit:
            lines.append(f'  ... and {len(entries) - limit} more')
    return '\n'.join(lines)


def read_checkpoint(path: str, require_state_dict: bool = True,
                    map_location: str = 'cpu') -> Tuple[dict, 'OrderedDict']:
    """Load a checkpoint file and its (``module.``-free) state dict.

    ``torch.load(weights_only=True)`` is tried first; mmengine Runner
    checkpoints hold mmengine objects (message hub buffers), so they are
    then read with the allowlist of
    :mod:`projects.paver.engine.runner_checkpoints`.

    Args:
        path (str): Checkpoint file.
        require_state_dict (bool): Raise when the file holds no state dict;
            when False an empty one is returned instead.
        map_location (str): ``torch.load`` location. Defaults to 'cpu'.

    Returns:
        tuple[dict, OrderedDict]: The loaded object (a dict) and its state
        dict (``ckpt['state_dict']``, ``ckpt['model']``, or the dict itself
        when every value is a tensor).
    """
    import os.path as osp
    import torch

    def load_weights_only():
        # mmap: a refused safe load costs no read of the tensors, and only
        # the tensors used are read; legacy (non-zip) files cannot be mapped.
        try:
            return torch.load(path, map_location=map_location,
                              weights_only=True, mmap=True)
        except RuntimeError as e:
            if 'mmap' not in str(e) and 'zipfile' not in str(e):
                raise
        return torch.load(path, map_location=map_location, weights_only=True)

    if not osp.isfile(path):
        raise FileNotFoundError(f'checkpoint not found: {path}')
    try:
        ckpt = load_weights_only()
    except Exception:  # noqa: BLE001 - the safe unpickler raises anything
        # Not plain tensors and built-ins (e.g. an mmengine MessageHub), or
        # not a torch file at all: the allowlisted Runner-checkpoint loader
        # tells which (it needs the plugin's environment).
        try:
            from projects.paver.engine.runner_checkpoints import \
                load_runner_checkpoint
            ckpt = load_runner_checkpoint(path, map_location)
        except Exception as e:  # noqa: BLE001 - any unreadable file
            raise ValueError(f'{path}: not a readable torch checkpoint '
                             f'({type(e).__name__}: {e})') from e
    if not isinstance(ckpt, dict):
        raise ValueError(f'{path}: expected a dict checkpoint, got '
                         f'{type(ckpt).__name__}')
    for key in ('state_dict', 'model'):
        if isinstance(ckpt.get(key), dict):
            state_dict = ckpt[key]
            break
    else:
        if ckpt and all(torch.is_tensor(v) for v in ckpt.values()):
            state_dict = ckpt
        elif require_state_dict:
            top = sorted(map(str, ckpt))[:10]
            raise ValueError(f'{path}: no state_dict in the checkpoint '
                             f'(top-level keys: {top})')
        else:
            state_dict = {}
    bad = [k for k, v in state_dict.items() if not torch.is_tensor(v)]
    if bad:
        raise ValueError(f'{path}: state_dict entries that are not tensors: '
                         f'{bad[:10]}')
    return ckpt, strip_module_prefix(state_dict)


def checkpoint_kind(ckpt: Mapping, state_dict: Mapping[str, object]) -> str:
    """What a checkpoint is.

    Returns:
        str: ``'export'`` (written by tools/export_encoder.py), ``'paver'``
        (a full PAVER pretraining checkpoint: encoder and PAVER head),
        ``'encoder'`` (encoder keys without a PAVER head, e.g. a VAD
        checkpoint) or ``'none'`` (no transferable key).
    """
    meta = ckpt.get('meta') if isinstance(ckpt, Mapping) else None
    if isinstance(meta, Mapping) and meta.get('format') == EXPORT_FORMAT:
        return 'export'
    has_encoder = any(is_transferable(k) for k in state_dict)
    if not has_encoder:
        return 'none'
    if any(k.startswith(PAVER_HEAD_PREFIX) for k in state_dict):
        return 'paver'
    return 'encoder'


def non_finite(tensors: Mapping[str, object]) -> List[Tuple[str, str]]:
    """(key, 'N NaN, M inf of K values') for floating tensors with NaN/inf.

    A NaN or inf element always makes the sum non-finite, so a finite sum
    proves the tensor finite (one cheap reduction); the rest (including a
    sum that merely overflowed) are counted element by element.

    Args:
        tensors (Mapping[str, Tensor]): Name -> tensor.

    Returns:
        list[tuple[str, str]]: Offending names with their counts.
    """
    import torch
    out = []
    for k, t in tensors.items():
        if not (t.is_floating_point() or t.is_complex()):
            continue
        if bool(torch.isfinite(t.sum())):
            continue
        nan = int(torch.isnan(t).sum())
        inf = int(torch.isinf(t).sum())
        if nan or inf:
            out.append((k, f'{nan} NaN, {inf} inf of {t.numel()} values'))
    return out
