"""BEVFormer temporal self-attention (VAD's ``TemporalSelfAttention``)."""
import math
from typing import Optional

import torch
import torch.nn as nn
from mmengine.model import BaseModule, constant_init, xavier_init
from torch import Tensor

from mmdet3d.registry import MODELS
from .ms_deform_attn_dispatch import ms_deform_attn


@MODELS.register_module()
class PaverTemporalSelfAttention(BaseModule):
    """Deformable self-attention over a queue of two BEV maps.

    Parameter names and shapes are VAD's: ``sampling_offsets`` maps the
    concatenation ``[prev_bev ; query]`` (``embed_dims * num_bev_queue``
    inputs) to ``num_bev_queue * num_heads * num_levels * num_points * 2``
    offsets, ``attention_weights`` to half as many weights, then
    ``value_proj`` and ``output_proj`` (``embed_dims -> embed_dims``).

    Numbers kept from VAD:
      * no previous BEV: ``value = [query, query]`` built from the query
        *before* the positional encoding is added (VAD stacks the raw query);
      * the two queue entries are sampled separately and averaged.

    One deliberate difference: VAD concatenates ``value[:bs]`` to the query,
    which for ``bs > 1`` takes the first ``bs`` rows of the
    ``[b0, b0, b1, b1, ...]`` stack, so sample 1 reads sample 0's BEV. Here
    each sample uses its own first queue entry, which equals VAD at batch 1
    and makes every sample of a batch equal to its batch-1 result.

    Args:
        embed_dims (int): Channels C. Defaults to 256.
        num_heads (int): Attention heads. Defaults to 8.
        num_levels (int): BEV levels (1 in VAD configs). Defaults to 4
            (VAD's class default; the configs set 1).
        num_points (int): Sampling points per head and level. Defaults to 4.
        num_bev_queue (int): Queue length; VAD supports 2 only.
        im2col_step (int): CUDA kernel step. Defaults to 64.
        dropout (float): Dropout on the output before the residual.
        batch_first (bool): Must be True (VAD's setting).
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 embed_dims: int = 256,
                 num_heads: int = 8,
                 num_levels: int = 4,
                 num_points: int = 4,
                 num_bev_queue: int = 2,
                 im2col_step: int = 64,
                 dropout: float = 0.1,
                 batch_first: bool = True,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        if embed_dims % num_heads != 0:
            raise ValueError(f'PaverTemporalSelfAttention: embed_dims '
                             f'{embed_dims} not divisible by num_heads '
                             f'{num_heads}')
        if num_bev_queue != 2:
            raise ValueError('PaverTemporalSelfAttention: num_bev_queue must '
                             f'be 2 (VAD), got {num_bev_queue}')
        if not batch_first:
            raise ValueError('PaverTemporalSelfAttention: only batch_first='
                             'True (VAD) is supported')
        self.embed_dims = embed_dims
        self.num_heads = num_heads
        self.num_levels = num_levels
        self.num_points = num_points
        self.num_bev_queue = num_bev_queue
        self.im2col_step = im2col_step
        self.batch_first = batch_first
        self.dropout = nn.Dropout(dropout)
        in_dims = embed_dims * num_bev_queue
        num_samples = num_bev_queue * num_heads * num_levels * num_points
        self.sampling_offsets = nn.Linear(in_dims, num_samples * 2)
        self.attention_weights = nn.Linear(in_dims, num_samples)
        self.value_proj = nn.Linear(embed_dims, embed_dims)
        self.output_proj = nn.Linear(embed_dims, embed_dims)
        self.init_weights()

    def init_weights(self) -> None:
        """VAD's init: offsets on a ring of 8 directions, zero weights."""
        constant_init(self.sampling_offsets, 0.)
        thetas = torch.arange(
            self.num_heads,
            dtype=torch.float32) * (2.0 * math.pi / self.num_heads)
        grid_init = torch.stack([thetas.cos(), thetas.sin()], -1)
        grid_init = (grid_init / grid_init.abs().max(-1, keepdim=True)[0])
        grid_init = grid_init.view(self.num_heads, 1, 1, 2).repeat(
            1, self.num_levels * self.num_bev_queue, self.num_points, 1)
        for i in range(self.num_points):
            grid_init[:, :, i, :] *= i + 1
        self.sampling_offsets.bias.data = grid_init.view(-1).to(
            self.sampling_offsets.bias.device)
        constant_init(self.attention_weights, val=0., bias=0.)
        xavier_init(self.value_proj, distribution='uniform', bias=0.)
        xavier_init(self.output_proj, distribution='uniform', bias=0.)
        self._is_init = True

    def forward(self,
                query: Tensor,
                value: Optional[Tensor] = None,
                identity: Optional[Tensor] = None,
                query_pos: Optional[Tensor] = None,
                key_padding_mask: Optional[Tensor] = None,
                reference_points: Optional[Tensor] = None,
                spatial_shapes: Optional[Tensor] = None,
                level_start_index: Optional[Tensor] = None,
                **kwargs) -> Tensor:
        """Attend from each BEV query to the BEV queue.

        Args:
            query (Tensor): BEV queries, shape (B, Q, C), Q = bev_h * bev_w,
                flattened row-major (``q = row * W + col``).
            value (Tensor, optional): BEV queue stacked per sample,
                ``[prev_0, cur_0, prev_1, cur_1, ...]``, shape (2B, Q, C).
                None: ``[query, query]`` (no previous BEV).
            identity (Tensor, optional): Residual, default ``query``.
            query_pos (Tensor, optional): Positional encoding (B, Q, C),
                added to the query only (not to the value).
            key_padding_mask (Tensor, optional): (2B, Q) bool, True = pad.
            reference_points (Tensor): Normalised BEV (x, y) in [0, 1],
                shape (2B, Q, num_levels, 2).
            spatial_shapes (Tensor): (L, 2) long, (bev_h, bev_w).
            level_start_index (Tensor): (L,) long.

        Returns:
            Tensor: shape (B, Q, C).
        """
        bs, num_query, embed_dims = query.shape
        if value is None:
            # Before query_pos is added: VAD's no-prev-BEV behaviour.
            value = torch.stack([query, query],
                                1).reshape(bs * 2, num_query, embed_dims)
        if identity is None:
            identity = query
        if query_pos is not None:
            query = query + query_pos
        num_value = value.shape[1]
        expected = int((spatial_shapes[:, 0] * spatial_shapes[:, 1]).sum())
        if expected != num_value or value.shape[0] != bs * 2:
            raise ValueError(
                f'PaverTemporalSelfAttention: value shape {tuple(value.shape)}'
                f' does not match (2 * {bs}, {expected}, C) from '
                f'spatial_shapes {spatial_shapes.tolist()}')

        # Per-sample first queue entry (VAD: value[:bs], coupled for bs > 1).
        first = value.view(bs, self.num_bev_queue, num_value, embed_dims)[:, 0]
        query = torch.cat([first, query], -1)  # (B, Q, 2C)
        value = self.value_proj(value)
        if key_padding_mask is not None:
            value = value.masked_fill(key_padding_mask[..., None], 0.0)
        value = value.reshape(bs * self.num_bev_queue, num_value,
                              self.num_heads, -1)

        sampling_offsets = self.sampling_offsets(query).view(
            bs, num_query, self.num_heads, self.num_bev_queue, self.num_levels,
            self.num_points, 2)
        attention_weights = self.attention_weights(query).view(
            bs, num_query, self.num_heads, self.num_bev_queue,
            self.num_levels * self.num_points).softmax(-1)
        attention_weights = attention_weights.view(bs, num_query,
                                                   self.num_heads,
                                                   self.num_bev_queue,
                                                   self.num_levels,
                                                   self.num_points)
        # (B, Q, heads, queue, ...) -> (B * queue, Q, heads, ...)
        attention_weights = attention_weights.permute(
            0, 3, 1, 2, 4, 5).reshape(bs * self.num_bev_queue, num_query,
                                      self.num_heads, self.num_levels,
                                      self.num_points).contiguous()
        sampling_offsets = sampling_offsets.permute(
            0, 3, 1, 2, 4, 5, 6).reshape(bs * self.num_bev_queue, num_query,
                                         self.num_heads, self.num_levels,
                                         self.num_points, 2)

        if reference_points.shape[-1] != 2:
            raise ValueError('PaverTemporalSelfAttention: reference_points '
                             'must end in (x, y), got shape '
                             f'{tuple(reference_points.shape)}')
        offset_normalizer = torch.stack(
            [spatial_shapes[..., 1], spatial_shapes[..., 0]], -1)
        sampling_locations = reference_points[:, :, None, :, None, :] + \
            sampling_offsets / offset_normalizer[None, None, None, :, None, :]

        output = ms_deform_attn(value, spatial_shapes, level_start_index,
                                sampling_locations, attention_weights,
                                self.im2col_step)  # (2B, Q, C)
        output = output.to(query.dtype)
        # Average the two queue entries of each sample.
        output = output.view(bs, self.num_bev_queue, num_query,
                             embed_dims).mean(1)
        output = self.output_proj(output)
        return self.dropout(output) + identity
