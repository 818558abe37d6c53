"""Pack images, metadata and PAVER's targets for the model."""
import inspect
from typing import Dict, Sequence

import numpy as np
import torch
from mmengine.structures import BaseDataElement

from mmdet3d.datasets.transforms import Pack3DDetInputs
from mmdet3d.registry import TRANSFORMS

# results key -> field of ``data_sample.gt_paver``, with its dtype.
PAVER_TARGET_FIELDS: Dict[str, tuple] = {
    'action_states': ('states', torch.float32),
    'action_centers': ('centers', torch.float32),
    'action_headings': ('headings', torch.float32),
    'risk_target': ('risk', torch.float32),
    'unknown_target': ('unknown', torch.float32),
    'target_valid': ('valid', torch.bool),
    'corridor_mask': ('corridor_mask', torch.bool),
    'evidence_map': ('evidence_map', torch.uint8),
}

PAVER_META_KEYS = ('can_bus', 'lidar2ego', 'ego2global', 'ego_speed',
                   'speed_source', 'token', 'scene_token', 'timestamp')


@TRANSFORMS.register_module()
class PaverPack3DInputs(Pack3DDetInputs):
    """``Pack3DDetInputs`` plus PAVER's action targets.

    The action and target keys present in ``results`` (see
    ``PAVER_TARGET_FIELDS``) become tensors of ``data_sample.gt_paver``:
    ``states`` (S, T, 4) float32 (ego frame x, y, psi, v), ``centers`` (S, T, 2)
    float32 (LiDAR frame, m), ``headings`` (S, T) float32, ``risk`` and
    ``unknown`` (S, T) float32 in [0, 1], ``valid`` (S, T) bool,
    ``corridor_mask`` (H, W) bool, ``evidence_map`` (H, W) uint8. Everything
    else is packed as by ``Pack3DDetInputs``; ``PAVER_META_KEYS`` are added to
    the meta keys.

    Args:
        keys (tuple[str]): Input keys, as for ``Pack3DDetInputs``.
        meta_keys (tuple[str]): Meta keys; defaults to ``Pack3DDetInputs``'s
            plus ``PAVER_META_KEYS``.
    """

    def __init__(self, keys: Sequence[str] = ('img', ),
                 meta_keys: Sequence[str] = ()) -> None:
        if not meta_keys:
            base_meta = inspect.signature(
                Pack3DDetInputs.__init__).parameters['meta_keys'].default
            meta_keys = tuple(base_meta) + PAVER_META_KEYS
        super().__init__(keys=tuple(keys), meta_keys=tuple(meta_keys))

    def pack_single_results(self, results: dict) -> dict:
        gt_paver = BaseDataElement()
        for key, (field, dtype) in PAVER_TARGET_FIELDS.items():
            if key in results:
                value = results[key]
                if not isinstance(value, torch.Tensor):
                    value = torch.from_numpy(np.ascontiguousarray(value))
                gt_paver.set_field(value.to(dtype), field)
        packed = super().pack_single_results(results)
        packed['data_samples'].gt_paver = gt_paver
        return packed
