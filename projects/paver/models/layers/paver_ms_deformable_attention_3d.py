"""Deformable attention from pillar reference points (VAD's
``MSDeformableAttention3D``)."""
import math
from typing import Optional

import torch
import torch.nn as nn
from mmengine.model import BaseModule, constant_init, xavier_init
from torch import Tensor

from mmdet3d.registry import MODELS
from .ms_deform_attn_dispatch import ms_deform_attn


@MODELS.register_module()
class PaverMSDeformableAttention3D(BaseModule):
    """Deformable attention of BEV queries into one camera's features.

    Each query carries ``D`` projected pillar points (``num_Z_anchors``); its
    ``num_points`` offsets per head and level are split into
    ``num_points // D`` offsets around each of the ``D`` points, the layout
    VAD uses (point index ``p = i * D + z``). There is no output projection
    and no residual here: :class:`PaverSpatialCrossAttention` owns both, so
    the parameters are exactly VAD's ``sampling_offsets``
    ``[heads * levels * points * 2, C]``, ``attention_weights``
    ``[heads * levels * points, C]`` and ``value_proj`` ``[C, C]``.

    Args:
        embed_dims (int): Channels C. Defaults to 256.
        num_heads (int): Attention heads. Defaults to 8.
        num_levels (int): Image feature levels L. Defaults to 4.
        num_points (int): Sampling points per head and level; must be a
            multiple of the number of pillar points. Defaults to 8.
        im2col_step (int): CUDA kernel step. Defaults to 64.
        batch_first (bool): Must be True (VAD's setting).
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 embed_dims: int = 256,
                 num_heads: int = 8,
                 num_levels: int = 4,
                 num_points: int = 8,
                 im2col_step: int = 64,
                 batch_first: bool = True,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        if embed_dims % num_heads != 0:
            raise ValueError(f'PaverMSDeformableAttention3D: embed_dims '
                             f'{embed_dims} not divisible by num_heads '
                             f'{num_heads}')
        if not batch_first:
            raise ValueError('PaverMSDeformableAttention3D: only batch_first'
                             '=True (VAD) is supported')
        self.embed_dims = embed_dims
        self.num_heads = num_heads
        self.num_levels = num_levels
        self.num_points = num_points
        self.im2col_step = im2col_step
        self.batch_first = batch_first
        num_samples = num_heads * num_levels * num_points
        self.sampling_offsets = nn.Linear(embed_dims, num_samples * 2)
        self.attention_weights = nn.Linear(embed_dims, num_samples)
        self.value_proj = nn.Linear(embed_dims, embed_dims)
        self.init_weights()

    def init_weights(self) -> None:
        """VAD's init: offsets on a ring of 8 directions, zero weights."""
        constant_init(self.sampling_offsets, 0.)
        thetas = torch.arange(
            self.num_heads,
            dtype=torch.float32) * (2.0 * math.pi / self.num_heads)
        grid_init = torch.stack([thetas.cos(), thetas.sin()], -1)
        grid_init = (grid_init / grid_init.abs().max(-1, keepdim=True)[0])
        grid_init = grid_init.view(self.num_heads, 1, 1,
                                   2).repeat(1, self.num_levels,
                                             self.num_points, 1)
        for i in range(self.num_points):
            grid_init[:, :, i, :] *= i + 1
        self.sampling_offsets.bias.data = grid_init.view(-1).to(
            self.sampling_offsets.bias.device)
        constant_init(self.attention_weights, val=0., bias=0.)
        xavier_init(self.value_proj, distribution='uniform', bias=0.)
        self._is_init = True

    def forward(self,
                query: Tensor,
                value: Tensor,
                reference_points: Tensor,
                spatial_shapes: Tensor,
                level_start_index: Tensor,
                key_padding_mask: Optional[Tensor] = None,
                **kwargs) -> Tensor:
        """Sample one camera's features around each query's pillar points.

        Args:
            query (Tensor): Queries, shape (B', Q', C) (B' = batch x cams).
            value (Tensor): Flattened multi-level features, shape
                (B', sum_l h_l * w_l, C).
            reference_points (Tensor): Projected pillar points, normalised
                image (u, v) in [0, 1], shape (B', Q', D, 2).
            spatial_shapes (Tensor): (L, 2) long, (h, w) per level.
            level_start_index (Tensor): (L,) long.
            key_padding_mask (Tensor, optional): (B', num_value) bool.

        Returns:
            Tensor: shape (B', Q', C), no residual added.
        """
        bs, num_query, _ = query.shape
        num_value = value.shape[1]
        expected = int((spatial_shapes[:, 0] * spatial_shapes[:, 1]).sum())
        if expected != num_value:
            raise ValueError(
                f'PaverMSDeformableAttention3D: value has {num_value} keys, '
                f'spatial_shapes {spatial_shapes.tolist()} give {expected}')
        if reference_points.shape[-1] != 2:
            raise ValueError('PaverMSDeformableAttention3D: reference_points '
                             'must end in (u, v), got shape '
                             f'{tuple(reference_points.shape)}')
        num_z = reference_points.shape[2]
        if self.num_points % num_z != 0:
            raise ValueError(
                f'PaverMSDeformableAttention3D: num_points {self.num_points} '
                f'is not a multiple of the {num_z} pillar points')

        value = self.value_proj(value)
        if key_padding_mask is not None:
            value = value.masked_fill(key_padding_mask[..., None], 0.0)
        value = value.view(bs, num_value, self.num_heads, -1)
        sampling_offsets = self.sampling_offsets(query).view(
            bs, num_query, self.num_heads, self.num_levels, self.num_points, 2)
        attention_weights = self.attention_weights(query).view(
            bs, num_query, self.num_heads,
            self.num_levels * self.num_points).softmax(-1)
        attention_weights = attention_weights.view(bs, num_query,
                                                   self.num_heads,
                                                   self.num_levels,
                                                   self.num_points)

        offset_normalizer = torch.stack(
            [spatial_shapes[..., 1], spatial_shapes[..., 0]], -1)
        sampling_offsets = sampling_offsets / \
            offset_normalizer[None, None, None, :, None, :]
        # Points p = i * D + z sit around pillar point z (VAD's layout).
        sampling_offsets = sampling_offsets.view(bs, num_query, self.num_heads,
                                                 self.num_levels,
                                                 self.num_points // num_z,
                                                 num_z, 2)
        sampling_locations = reference_points[:, :, None, None, None, :, :] \
            + sampling_offsets
        sampling_locations = sampling_locations.view(bs, num_query,
                                                     self.num_heads,
                                                     self.num_levels,
                                                     self.num_points, 2)

        output = ms_deform_attn(value, spatial_shapes, level_start_index,
                                sampling_locations, attention_weights,
                                self.im2col_step)
        return output.to(query.dtype)
