"""BEVFormer spatial cross-attention (VAD's ``SpatialCrossAttention``)."""
from typing import Optional

import torch
import torch.nn as nn
from mmengine.model import BaseModule, xavier_init
from torch import Tensor

from mmdet3d.registry import MODELS


@MODELS.register_module()
class PaverSpatialCrossAttention(BaseModule):
    """Cross-attention from BEV queries to the cameras that see them.

    For each camera only the queries with at least one pillar point inside
    the image are gathered (a "rebatch" that saves memory), attended by the
    inner :class:`PaverMSDeformableAttention3D`, scattered back, summed over
    cameras and divided by the number of cameras that see the query (at
    least 1). Then ``output_proj``, dropout and the residual. Parameters are
    VAD's: ``deformable_attention.*`` and ``output_proj``.

    VAD picks the gathered queries of every sample with *sample 0's* camera
    mask, which couples the samples of a batch. Here each sample uses its own
    mask (a padded gather per sample and camera): identical to VAD at batch 1,
    and each sample of a batch equals its batch-1 result.

    The layer receives no positional encoding (VAD passes ``query_pos=None``
    to it).

    Args:
        embed_dims (int): Channels C. Defaults to 256.
        num_cams (int): Cameras N. Defaults to 6.
        dropout (float): Dropout before the residual. Defaults to 0.1.
        deformable_attention (dict): Config of the inner attention.
        batch_first (bool): Queries are (B, Q, C). Kept for VAD config parity.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 embed_dims: int = 256,
                 num_cams: int = 6,
                 dropout: float = 0.1,
                 deformable_attention: dict = dict(
                     type='PaverMSDeformableAttention3D',
                     embed_dims=256,
                     num_levels=4),
                 batch_first: bool = True,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        self.embed_dims = embed_dims
        self.num_cams = num_cams
        self.batch_first = batch_first
        self.dropout = nn.Dropout(dropout)
        self.deformable_attention = MODELS.build(deformable_attention)
        self.output_proj = nn.Linear(embed_dims, embed_dims)
        self.init_weights()

    def init_weights(self) -> None:
        """VAD's init of the output projection."""
        xavier_init(self.output_proj, distribution='uniform', bias=0.)

    def forward(self,
                query: Tensor,
                value: Tensor,
                reference_points_cam: Tensor,
                bev_mask: Tensor,
                spatial_shapes: Tensor,
                level_start_index: Tensor,
                residual: Optional[Tensor] = None,
                **kwargs) -> Tensor:
        """Aggregate image features into the BEV queries.

        Args:
            query (Tensor): BEV queries, shape (B, Q, C).
            value (Tensor): Flattened camera features, shape
                (N, sum_l h_l * w_l, B, C) (VAD's layout).
            reference_points_cam (Tensor): Normalised image (u, v) of every
                pillar point, shape (N, B, Q, D, 2).
            bev_mask (Tensor): Pillar point inside camera n's image,
                bool, shape (N, B, Q, D).
            spatial_shapes (Tensor): (L, 2) long.
            level_start_index (Tensor): (L,) long.
            residual (Tensor, optional): Residual, default ``query``.

        Returns:
            Tensor: shape (B, Q, C).
        """
        inp_residual = query if residual is None else residual
        bs, num_query, embed_dims = query.shape
        num_cams, num_value, value_bs, _ = value.shape
        if num_cams != self.num_cams or value_bs != bs:
            raise ValueError(
                f'PaverSpatialCrossAttention: value shape '
                f'{tuple(value.shape)}, expected ({self.num_cams}, L, {bs}, '
                f'{embed_dims})')
        num_z = reference_points_cam.shape[3]

        # Queries that camera n sees in sample b: any pillar point visible.
        seen = bev_mask.any(-1).permute(1, 0, 2)  # (B, N, Q)
        counts = seen.sum(-1)  # (B, N)
        max_len = max(int(counts.max()), 1)
        # Stable sort puts the seen query indices first, in ascending order.
        order = torch.sort(
            (~seen).to(torch.uint8), dim=-1, stable=True)[1][..., :max_len]
        slot_valid = (
            torch.arange(max_len, device=query.device) < counts[..., None]
        )  # (B, N, max_len)

        index_q = order.unsqueeze(-1).expand(-1, -1, -1, embed_dims)
        queries_rebatch = torch.gather(
            query[:, None].expand(-1, num_cams, -1, -1), 2, index_q)
        queries_rebatch = queries_rebatch * slot_valid[..., None]
        ref_cam = reference_points_cam.permute(1, 0, 2, 3, 4)  # (B,N,Q,D,2)
        index_r = order[..., None, None].expand(-1, -1, -1, num_z, 2)
        ref_rebatch = torch.gather(ref_cam, 2, index_r)
        ref_rebatch = ref_rebatch * slot_valid[..., None, None]

        value = value.permute(2, 0, 1, 3).reshape(bs * num_cams, num_value,
                                                  embed_dims)
        queries = self.deformable_attention(
            query=queries_rebatch.reshape(bs * num_cams, max_len, embed_dims),
            value=value,
            reference_points=ref_rebatch.reshape(bs * num_cams, max_len, num_z,
                                                 2),
            spatial_shapes=spatial_shapes,
            level_start_index=level_start_index).view(bs, num_cams, max_len,
                                                      embed_dims)

        # Scatter back (padding slots add zero) and sum over cameras.
        queries = queries * slot_valid[..., None]
        slots = query.new_zeros(bs, num_query, embed_dims)
        slots = slots.scatter_add(
            1, index_q.reshape(bs, num_cams * max_len, embed_dims),
            queries.reshape(bs, num_cams * max_len,
                            embed_dims).to(slots.dtype))
        count = seen.sum(1).clamp(min=1)  # (B, Q) cameras per query
        slots = slots / count[..., None]
        slots = self.output_proj(slots)
        return self.dropout(slots) + inp_residual
