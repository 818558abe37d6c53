"""The BEV part of VAD's ``pts_bbox_head``: queries, positional encoding and
the perception transformer, without any task decoder."""
from typing import List, Optional, Sequence

import torch
import torch.nn as nn
from mmengine.model import BaseModule
from torch import Tensor

from mmdet3d.registry import MODELS


@MODELS.register_module()
class PaverBEVHead(BaseModule):
    """Owns exactly the transferable BEV parameters of VAD's ``VADHead``.

    Mounted as the detector's ``pts_bbox_head`` so the state-dict keys are
    VAD's: ``bev_embedding.weight`` [H * W, C],
    ``positional_encoding.{row_embed,col_embed}.weight`` [H | W, C / 2] and
    ``transformer.*``. No object/map queries, branches or decoders are built.

    Args:
        bev_h (int): BEV rows H (along LiDAR y).
        bev_w (int): BEV columns W (along LiDAR x).
        transformer (dict): :class:`PaverPerceptionTransformer` config.
        positional_encoding (dict): mmdet ``LearnedPositionalEncoding``
            config (channels 0..C/2-1 from columns (x), C/2.. from rows (y)).
        pc_range (Sequence[float]): (x_min, y_min, z_min, x_max, y_max,
            z_max), metres, LiDAR frame.
        embed_dims (int): Channels C. Defaults to 256.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 bev_h: int,
                 bev_w: int,
                 transformer: dict,
                 positional_encoding: dict,
                 pc_range: Sequence[float] = (-15., -30., -2., 15., 30., 2.),
                 embed_dims: int = 256,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        self.bev_h = bev_h
        self.bev_w = bev_w
        self.embed_dims = embed_dims
        self.pc_range = tuple(float(v) for v in pc_range)
        # VAD: real_w from x, real_h from y; grid_length = (dy, dx).
        self.real_w = self.pc_range[3] - self.pc_range[0]
        self.real_h = self.pc_range[4] - self.pc_range[1]
        self.bev_embedding = nn.Embedding(bev_h * bev_w, embed_dims)
        self.positional_encoding = MODELS.build(positional_encoding)
        self.transformer = MODELS.build(transformer)

    def init_weights(self) -> None:
        """Only the transformer is re-initialised, as in ``VADHead``:
        ``bev_embedding`` and the positional encoding keep PyTorch's
        ``nn.Embedding`` normal init (VADHead overrides ``init_weights``
        without calling its children's)."""
        self.transformer.init_weights()
        self._is_init = True

    def forward(self, mlvl_feats: Sequence[Tensor],
                img_metas: List[dict]) -> Tensor:
        """Encode the BEV.

        Args:
            mlvl_feats (Sequence[Tensor]): FPN levels, each (B, N, C, h, w).
            img_metas (list[dict]): See
                :meth:`PaverPerceptionTransformer.get_bev_features`.

        Returns:
            Tensor: (B, H * W, C), ``q = row * W + col``.
        """
        bs = mlvl_feats[0].shape[0]
        dtype = mlvl_feats[0].dtype
        bev_queries = self.bev_embedding.weight.to(dtype)
        bev_mask = torch.zeros((bs, self.bev_h, self.bev_w),
                               device=bev_queries.device, dtype=dtype)
        bev_pos = self.positional_encoding(bev_mask).to(dtype)
        return self.transformer.get_bev_features(
            mlvl_feats,
            bev_queries,
            self.bev_h,
            self.bev_w,
            grid_length=(self.real_h / self.bev_h, self.real_w / self.bev_w),
            bev_pos=bev_pos,
            img_metas=img_metas)
