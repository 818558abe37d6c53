"""The downstream models an encoder export is made for, one entry each.

A target is declarative: the repository and config it mirrors, the
encoder numbers (:class:`EncoderSpec`, from which every key and shape
follows), the numbers of its inputs (:class:`InputContract`: range,
normalisation, scale, camera order...), and how its checkpoint names the
encoder when they are not PAVER's (``key_map``). Adding a downstream model
is one more entry in :data:`TARGETS`; the export and the inspect tool read
it from there.

Standard library only.
"""
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from ..structures.bev_grid import (UNIAD_B2D_POINT_CLOUD_RANGE,
                                   VAD_POINT_CLOUD_RANGE)
from ..structures.conventions import B2D_CAMERA_ORDER
from .contract import BGR_STD1, IMAGENET_RGB, InputContract, contract_table
from .encoder_spec import EncoderSpec, Shape, expected_keys


@dataclass(frozen=True)
class DownstreamTarget:
    """One downstream model that loads the exported encoder.

    Args:
        name (str): Target name, as ``--target`` takes it.
        repo (str): GitHub repository the model lives in.
        config (str): The downstream config file it mirrors, relative to
            ``repo``.
        spec (EncoderSpec): The encoder numbers of that config.
        inputs (InputContract, optional): The input numbers of that
            config; None when not established.
        key_map (tuple[tuple[str, str]]): ``(paver_prefix,
            downstream_prefix)`` renames, first match wins; empty when the
            downstream checkpoint uses PAVER's (= VAD's) names.
        notes (str): What was checked to establish the names (shown by
            ``--help`` and the README).
    """
    name: str
    repo: str
    config: str
    spec: EncoderSpec
    inputs: Optional[InputContract] = None
    key_map: Tuple[Tuple[str, str], ...] = ()
    notes: str = ''

    def downstream_key(self, key: str) -> str:
        """The downstream checkpoint's name of PAVER key ``key``."""
        for src, dst in self.key_map:
            if key.startswith(src):
                return dst + key[len(src):]
        return key

    def contract(self) -> 'OrderedDict[str, object]':
        """The downstream config's contract (see :func:`contract_table`)."""
        return contract_table(self.spec, self.inputs)

    def expected_keys(self) -> 'OrderedDict[str, Shape]':
        """Downstream key -> shape of every exported tensor, in order."""
        return OrderedDict((self.downstream_key(k), s)
                           for k, s in expected_keys(self.spec).items())


_NUS_RANGE = VAD_POINT_CLOUD_RANGE
_VAD_NOTES = ("names and shapes are hustvl/VAD's (VADHead + VADPerception"
              "Transformer), which PAVER's state dict uses as is; the "
              'config at HEAD normalises ImageNet RGB, while VAD\'s '
              'docs/train_eval.md says its released weights used BGR std 1')
_GENAD_NOTES = (
    'names checked in wzzheng/GenAD (commit b16667f) and equal to VAD\'s: '
    'GenADHead is an mmdet DETRHead (positional_encoding = Learned'
    'PositionalEncoding row_embed/col_embed, transformer) with '
    'bev_embedding; GenADPerceptionTransformer has level_embeds '
    '(num_feature_levels=4), cams_embeds (num_cams=6), can_bus_mlp '
    '(Linear 18->128, ReLU, Linear 128->256, ReLU, norm) and encoder '
    '(BEVFormerEncoder of BEVFormerLayer: attentions.0 '
    'TemporalSelfAttention, attentions.1 SpatialCrossAttention.'
    'deformable_attention MSDeformableAttention3D + output_proj, ffns, '
    'norms); the encoder is VAD-Tiny\'s, inputs ImageNet RGB')

_UNIAD_B2D_RANGE = UNIAD_B2D_POINT_CLOUD_RANGE
_B2DZOO = 'Thinklab-SJTU/Bench2DriveZoo'
_UNIAD_TINY_B2D_NOTES = (
    'names checked in Thinklab-SJTU/Bench2DriveZoo (commit 10a2e5d) and '
    'equal to VAD\'s: UniADTrack (MVXTwoStageDetector: img_backbone, '
    'img_neck, pts_bbox_head; UniAD subclasses it) with BEVFormerTrackHead '
    '(mmcv/models/dense_heads/track_head.py, an mmdet DETRHead: '
    'positional_encoding = LearnedPositionalEncoding row_embed/col_embed of '
    'num_feats 128, transformer, bev_embedding nn.Embedding(bev_h * bev_w, '
    '256)); UniADPerceptionTransformer (mmcv/models/modules/transformer.py) '
    'has level_embeds (num_feature_levels=4), cams_embeds (num_cams=6), '
    'can_bus_mlp (Linear 18->128, ReLU, Linear 128->256, ReLU, norm) and '
    'encoder (BEVFormerEncoder of BEVFormerLayer: attentions.0 '
    'TemporalSelfAttention num_bev_queue=2, attentions.1 SpatialCross'
    'Attention.deformable_attention MSDeformableAttention3D + output_proj, '
    'ffns, norms); the encoder of tiny_track_map_b2d.py and tiny_e2e_b2d.py: '
    'ResNet-50 out_indices (1, 2, 3), FPN 4 outputs, 3 layers, 100 x 100 '
    'BEV over [-51.2, 51.2) m, SCA 4 levels x 8 points, full 1600 x 900 '
    'images padded to 928, BGR std 1, cameras in prepare_B2D.py\'s order; '
    'the config freezes the whole backbone (frozen_stages=4, '
    'freeze_img_backbone), so it uses the exported backbone as is')
_VAD_BASE_B2D_NOTES = (
    'names checked in Thinklab-SJTU/Bench2DriveZoo (commit 10a2e5d): '
    'mmcv/models/dense_heads/VAD_head.py and '
    'mmcv/models/modules/VAD_transformer.py are hustvl/VAD\'s VADHead and '
    'VADPerceptionTransformer with other import paths, so the names are '
    'VAD\'s; the encoder is VAD-Base\'s (200 x 200 over VAD\'s range, 6 '
    'layers, 4 levels, scale 0.8), inputs ImageNet RGB, cameras in '
    'prepare_B2D.py\'s order (FRONT, FRONT_LEFT, FRONT_RIGHT, BACK, '
    'BACK_LEFT, BACK_RIGHT), not nuScenes\'')

# The encoders several targets share: VAD-Tiny's (also GenAD's) and
# VAD-Base's (also Bench2DriveZoo's VAD).
_VAD_TINY_ENCODER = EncoderSpec(
    bev_h=100,
    bev_w=100,
    num_layers=3,
    num_levels=1,
    backbone_out_indices=(3, ))
_VAD_BASE_ENCODER = EncoderSpec(
    bev_h=200,
    bev_w=200,
    num_layers=6,
    num_levels=4,
    backbone_out_indices=(1, 2, 3))

#: Every downstream target by name.
TARGETS: Dict[str, DownstreamTarget] = OrderedDict((t.name, t) for t in (
    DownstreamTarget(
        name='vad-tiny',
        repo='hustvl/VAD',
        config='projects/configs/VAD/VAD_tiny_e2e.py',
        spec=_VAD_TINY_ENCODER,
        inputs=InputContract(
            point_cloud_range=_NUS_RANGE, img_norm=IMAGENET_RGB,
            img_scale=0.4),
        notes=_VAD_NOTES),
    DownstreamTarget(
        name='vad-base',
        repo='hustvl/VAD',
        config='projects/configs/VAD/VAD_base_e2e.py',
        spec=_VAD_BASE_ENCODER,
        inputs=InputContract(
            point_cloud_range=_NUS_RANGE, img_norm=IMAGENET_RGB,
            img_scale=0.8),
        notes=_VAD_NOTES),
    DownstreamTarget(
        name='genad',
        repo='wzzheng/GenAD',
        config='projects/configs/GenAD/GenAD_config.py',
        spec=_VAD_TINY_ENCODER,
        inputs=InputContract(
            point_cloud_range=_NUS_RANGE, img_norm=IMAGENET_RGB,
            img_scale=0.4),
        notes=_GENAD_NOTES),
    DownstreamTarget(
        name='uniad-tiny-b2d',
        repo=_B2DZOO,
        config='adzoo/uniad/configs/stage1_track_map/tiny_track_map_b2d.py',
        spec=EncoderSpec(
            bev_h=100,
            bev_w=100,
            num_layers=3,
            num_levels=4,
            backbone_out_indices=(1, 2, 3)),
        inputs=InputContract(
            point_cloud_range=_UNIAD_B2D_RANGE,
            img_norm=BGR_STD1,
            img_scale=1.0,
            camera_order=B2D_CAMERA_ORDER),
        notes=_UNIAD_TINY_B2D_NOTES),
    DownstreamTarget(
        name='vad-base-b2d',
        repo=_B2DZOO,
        config='adzoo/vad/configs/VAD/VAD_base_e2e_b2d.py',
        spec=_VAD_BASE_ENCODER,
        inputs=InputContract(
            point_cloud_range=_NUS_RANGE,
            img_norm=IMAGENET_RGB,
            img_scale=0.8,
            camera_order=B2D_CAMERA_ORDER),
        notes=_VAD_BASE_B2D_NOTES),
))


def get_target(name: str) -> DownstreamTarget:
    """The target called ``name``.

    Raises:
        KeyError: No such target; the message lists the known ones.
    """
    if name not in TARGETS:
        raise KeyError(f'unknown downstream target {name!r}: expected one '
                       f'of {sorted(TARGETS)}')
    return TARGETS[name]


def target_of(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Name of the first target whose spec equals ``spec``, else None."""
    for name, target in TARGETS.items():
        if spec == target.spec:
            return name
    return None


def closest_target(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Target with the same BEV size (then also the same levels; then the
    same levels alone), else None.

    A damaged checkpoint (a layer removed) still has its BEV size, so it is
    compared against the target it was meant to be: VAD-Tiny and UniAD-Tiny
    share 100 x 100 and differ in levels (1 and 4). Targets that share one
    spec (the same encoder under several downstream names) count once, by
    the first of them.
    """
    if spec is None:
        return None
    exact = target_of(spec)
    if exact is not None:
        return exact
    firsts: Dict[EncoderSpec, str] = OrderedDict()
    for name, target in TARGETS.items():
        firsts.setdefault(target.spec, name)
    same_bev = [
        n for s, n in firsts.items()
        if (s.bev_h, s.bev_w) == (spec.bev_h, spec.bev_w)
    ]
    if len(same_bev) == 1:
        return same_bev[0]
    same_both = [
        n for s, n in firsts.items()
        if n in same_bev and s.num_levels == spec.num_levels
    ]
    if len(same_both) == 1:
        return same_both[0]
    same_levels = [
        n for s, n in firsts.items() if s.num_levels == spec.num_levels
    ]
    return same_levels[0] if len(same_levels) == 1 else None
