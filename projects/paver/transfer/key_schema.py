"""Which checkpoint keys are the transferable BEV encoder (docs/method.md,
section 7).

Names are PAVER's state-dict names, which are VAD's (hustvl/VAD, mmcv 1.x):
``img_backbone.*`` (mmdet ResNet, BN running statistics included),
``img_neck.*`` (mmdet FPN), ``pts_bbox_head.{bev_embedding,
positional_encoding}.*`` and ``pts_bbox_head.transformer.{level_embeds,
cams_embeds, can_bus_mlp, encoder}.*``. Everything else never transfers:
the PAVER head, and in a VAD-like checkpoint the decoders, map decoder,
reference points, task branches and motion/planning modules
(:data:`NEVER_TRANSFERRED` lists them for the reports).

Standard library only.
"""
from collections import OrderedDict
from typing import Mapping, Optional, Tuple

from ..structures.conventions import VAD_CAMERA_ORDER

HEAD = 'pts_bbox_head.'
TRANSFORMER = HEAD + 'transformer.'
ENCODER_LAYERS = TRANSFORMER + 'encoder.layers.'

#: (group, key prefix) in table order; a key belongs to the first group
#: whose prefix it starts with. ``level_embeds``/``cams_embeds`` are whole
#: names (no trailing dot): they match the name itself or ``name.*``.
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

#: Top-level module of the pretraining-only PAVER head.
PAVER_HEAD_PREFIX = 'paver_head.'

#: Modules that are never part of an export: the PAVER head, and VAD's
#: (and GenAD's) decoders, reference points, queries and task branches
#: (names from hustvl/VAD's VADHead and VADPerceptionTransformer). Not
#: used to decide transferability (:func:`group_of` is); tests check that
#: no group reaches into them.
NEVER_TRANSFERRED: Tuple[str, ...] = (
    PAVER_HEAD_PREFIX,
    TRANSFORMER + 'decoder.',
    TRANSFORMER + 'map_decoder.',
    TRANSFORMER + 'reference_points.',
    TRANSFORMER + 'map_reference_points.',
    HEAD + 'query_embedding.',
    HEAD + 'map_query_embedding.',
    HEAD + 'cls_branches.',
    HEAD + 'reg_branches.',
    HEAD + 'map_cls_branches.',
    HEAD + 'map_reg_branches.',
    HEAD + 'traj_branches.',
    HEAD + 'traj_cls_branches.',
    HEAD + 'ego_query.',
    HEAD + 'motion_mode_query.',
    HEAD + 'ego_fut_decoder.',
)

#: Rows of ``cams_embeds``: the camera order the encoder was fed in.
CAMERA_ORDER: Tuple[str, ...] = VAD_CAMERA_ORDER

_MODULE_PREFIX = 'module.'


def group_of(key: str) -> Optional[str]:
    """Group of a transferable key, None if it never transfers.

    Args:
        key (str): State-dict key in PAVER/VAD naming, no ``module.``.

    Returns:
        str | None: A name of :data:`GROUP_NAMES`, or None.
    """
    for group, prefix in GROUPS:
        if prefix.endswith('.'):
            if key.startswith(prefix):
                return group
        elif key == prefix or key.startswith(prefix + '.'):
            return group
    return None


def is_transferable(key: str) -> bool:
    """Whether a (PAVER/VAD-named, unprefixed) key belongs to the encoder."""
    return group_of(key) is not None


def module_of(key: str) -> str:
    """The module a key is reported under when it does not transfer.

    ``pts_bbox_head.transformer.<child>``, ``pts_bbox_head.<child>`` or the
    top-level module (``paver_head``), so that a report names VAD's parts.
    """
    parts = key.split('.')
    depth = 3 if key.startswith(TRANSFORMER) else (
        2 if key.startswith(HEAD) else 1)
    return '.'.join(parts[:depth])


def strip_module_prefix(state_dict: Mapping[str, object]) -> 'OrderedDict':
    """Drop the ``module.`` prefix that DDP-saved checkpoints carry."""
    out = OrderedDict()
    for k, v in state_dict.items():
        out[k[len(_MODULE_PREFIX):] if k.startswith(_MODULE_PREFIX) else k] = v
    return out
