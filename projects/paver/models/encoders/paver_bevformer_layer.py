"""One BEVFormer encoder layer (VAD's ``BEVFormerLayer``)."""
import copy
from typing import Optional, Sequence

import torch.nn as nn
from mmcv.cnn import build_norm_layer
from mmcv.cnn.bricks.transformer import FFN
from mmengine.model import BaseModule
from torch import Tensor

from mmdet3d.registry import MODELS

_OPS = ('self_attn', 'norm', 'cross_attn', 'ffn')


@MODELS.register_module()
class PaverBEVFormerLayer(BaseModule):
    """Temporal self-attention, spatial cross-attention and an FFN.

    Submodules are named as in VAD (mmcv 1.x ``MyCustomBaseTransformerLayer``)
    so the state_dict keys match: ``attentions.0`` (temporal self-attention),
    ``attentions.1`` (spatial cross-attention), ``ffns.0.layers.0.0``
    (``C -> feedforward_channels``), ``ffns.0.layers.1``
    (``feedforward_channels -> C``) and ``norms.{0,1,2}`` (LayerNorm).
    The residuals live inside the attentions and the FFN (post-norm).

    Args:
        attn_cfgs (Sequence[dict]): Configs of the attentions, in the order
            they appear in ``operation_order``.
        feedforward_channels (int): FFN hidden width. Defaults to 512.
        ffn_dropout (float): FFN dropout. Defaults to 0.
        operation_order (Sequence[str]): VAD: ``('self_attn', 'norm',
            'cross_attn', 'norm', 'ffn', 'norm')``.
        act_cfg (dict): FFN activation. Defaults to in-place ReLU.
        norm_cfg (dict): Norm layer. Defaults to LayerNorm.
        ffn_num_fcs (int): FFN linear layers. Defaults to 2.
        batch_first (bool): Must be True.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 attn_cfgs: Sequence[dict],
                 feedforward_channels: int = 512,
                 ffn_dropout: float = 0.0,
                 operation_order: Sequence[str] = ('self_attn', 'norm',
                                                   'cross_attn', 'norm', 'ffn',
                                                   'norm'),
                 act_cfg: dict = dict(type='ReLU', inplace=True),
                 norm_cfg: dict = dict(type='LN'),
                 ffn_num_fcs: int = 2,
                 batch_first: bool = True,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        operation_order = tuple(operation_order)
        if not set(operation_order) <= set(_OPS):
            raise ValueError(f'PaverBEVFormerLayer: operation_order '
                             f'{operation_order} may only contain {_OPS}')
        num_attn = operation_order.count('self_attn') + \
            operation_order.count('cross_attn')
        if isinstance(attn_cfgs, dict):
            attn_cfgs = [copy.deepcopy(attn_cfgs) for _ in range(num_attn)]
        if len(attn_cfgs) != num_attn:
            raise ValueError(f'PaverBEVFormerLayer: {len(attn_cfgs)} attn_cfgs'
                             f' for {num_attn} attentions in operation_order')
        if not batch_first:
            raise ValueError('PaverBEVFormerLayer: only batch_first=True')
        self.operation_order = operation_order
        self.batch_first = batch_first
        self.pre_norm = operation_order[0] == 'norm'
        self.attentions = nn.ModuleList(
            [MODELS.build(copy.deepcopy(cfg)) for cfg in attn_cfgs])
        self.embed_dims = self.attentions[0].embed_dims
        self.ffns = nn.ModuleList([
            FFN(embed_dims=self.embed_dims,
                feedforward_channels=feedforward_channels,
                num_fcs=ffn_num_fcs,
                act_cfg=act_cfg,
                ffn_drop=ffn_dropout)
            for _ in range(operation_order.count('ffn'))
        ])
        self.norms = nn.ModuleList([
            build_norm_layer(norm_cfg, self.embed_dims)[1]
            for _ in range(operation_order.count('norm'))
        ])

    def forward(self,
                query: Tensor,
                value: Tensor,
                bev_pos: Tensor,
                ref_2d: Tensor,
                bev_h: int,
                bev_w: int,
                reference_points_cam: Tensor,
                bev_mask: Tensor,
                spatial_shapes: Tensor,
                level_start_index: Tensor,
                prev_bev: Optional[Tensor] = None) -> Tensor:
        """Run the operations in order.

        Args:
            query (Tensor): BEV queries (B, Q, C).
            value (Tensor): Camera features (N, sum_l h_l w_l, B, C).
            bev_pos (Tensor): BEV positional encoding (B, Q, C); only the
                temporal self-attention receives it.
            ref_2d (Tensor): Temporal reference points (2B, Q, 1, 2).
            bev_h (int): BEV rows H (y). bev_w (int): BEV columns W (x).
            reference_points_cam (Tensor): (N, B, Q, D, 2).
            bev_mask (Tensor): (N, B, Q, D) bool.
            spatial_shapes (Tensor): Image levels (L, 2) long.
            level_start_index (Tensor): (L,) long.
            prev_bev (Tensor, optional): BEV queue (2B, Q, C); None = single
                frame.

        Returns:
            Tensor: (B, Q, C).
        """
        norm_index = attn_index = ffn_index = 0
        identity = query
        bev_shape = query.new_tensor([[bev_h, bev_w]]).long()
        bev_start = bev_shape.new_zeros((1, ))
        for layer in self.operation_order:
            if layer == 'self_attn':
                query = self.attentions[attn_index](
                    query,
                    value=prev_bev,
                    identity=identity if self.pre_norm else None,
                    query_pos=bev_pos,
                    reference_points=ref_2d,
                    spatial_shapes=bev_shape,
                    level_start_index=bev_start)
                attn_index += 1
                identity = query
            elif layer == 'norm':
                query = self.norms[norm_index](query)
                norm_index += 1
            elif layer == 'cross_attn':
                query = self.attentions[attn_index](
                    query,
                    value=value,
                    residual=identity if self.pre_norm else None,
                    reference_points_cam=reference_points_cam,
                    bev_mask=bev_mask,
                    spatial_shapes=spatial_shapes,
                    level_start_index=level_start_index)
                attn_index += 1
                identity = query
            elif layer == 'ffn':
                query = self.ffns[ffn_index](
                    query, identity if self.pre_norm else None)
                ffn_index += 1
        return query
