"""Camera/level embeddings, CAN-bus MLP and the BEV encoder (the encoder
half of VAD's ``VADPerceptionTransformer``)."""
from typing import List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn as nn
from mmengine.model import BaseModule, xavier_init
from torch import Tensor

from mmdet3d.registry import MODELS
from ..layers.paver_ms_deformable_attention_3d import \
    PaverMSDeformableAttention3D
from ..layers.paver_temporal_self_attention import PaverTemporalSelfAttention


def _first_camera_hw(img_shape: Sequence) -> Tuple[int, int]:
    """(height, width) of the first camera from an ``img_shape`` entry that
    is either one (H, W[, C]) tuple or a per-camera list of them."""
    first = img_shape[0]
    if isinstance(first, (list, tuple, np.ndarray)):
        return int(first[0]), int(first[1])
    return int(img_shape[0]), int(img_shape[1])


@MODELS.register_module()
class PaverPerceptionTransformer(BaseModule):
    """Builds the encoder inputs from image features and runs the encoder.

    State-dict keys (VAD's): ``level_embeds`` [num_feature_levels, C],
    ``cams_embeds`` [num_cams, C], ``can_bus_mlp.{0,2,norm}`` (Linear 18 ->
    C/2, ReLU, Linear C/2 -> C, ReLU, LayerNorm added by name) and
    ``encoder.*``. No detection/map decoder, no ``reference_points`` layers.

    Numbers kept from VAD:
      * ``level_embeds`` has ``num_feature_levels = 4`` rows even when only
        one FPN level is used (row ``l`` is added to level ``l``);
      * the CAN-bus vector (18,) goes through the MLP and is added to every
        BEV query; the grid shift comes from ``can_bus[0:2]`` (translation
        delta, m) and ``can_bus[-2]`` (ego yaw, rad) in float64 as VAD does.
        With a single-frame queue ``can_bus[0:3] = 0`` so the shift is 0;
      * ``rotate_center = (100, 100)`` for every grid size (VAD's default;
        it would only rotate a previous BEV, which PAVER does not have).

    Args:
        encoder (dict): :class:`PaverBEVFormerEncoder` config.
        num_feature_levels (int): Rows of ``level_embeds``. Defaults to 4.
        num_cams (int): Cameras, rows of ``cams_embeds``. Defaults to 6.
        embed_dims (int): Channels C. Defaults to 256.
        rotate_prev_bev (bool): VAD flag, kept for config parity; there is
            no previous BEV in single-frame pretraining.
        use_shift (bool): Apply the ego-motion shift. Defaults to True.
        use_can_bus (bool): Add the CAN-bus MLP output. Defaults to True.
        can_bus_norm (bool): LayerNorm at the end of the MLP.
        use_cams_embeds (bool): Add camera embeddings. Defaults to True.
        rotate_center (Sequence[int]): VAD's rotation centre, (100, 100).
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 encoder: dict,
                 num_feature_levels: int = 4,
                 num_cams: int = 6,
                 embed_dims: int = 256,
                 rotate_prev_bev: bool = True,
                 use_shift: bool = True,
                 use_can_bus: bool = True,
                 can_bus_norm: bool = True,
                 use_cams_embeds: bool = True,
                 rotate_center: Sequence[int] = (100, 100),
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        self.encoder = MODELS.build(encoder)
        self.embed_dims = embed_dims
        self.num_feature_levels = num_feature_levels
        self.num_cams = num_cams
        self.rotate_prev_bev = rotate_prev_bev
        self.use_shift = use_shift
        self.use_can_bus = use_can_bus
        self.can_bus_norm = can_bus_norm
        self.use_cams_embeds = use_cams_embeds
        self.rotate_center = tuple(rotate_center)
        self.level_embeds = nn.Parameter(
            torch.empty(num_feature_levels, embed_dims))
        self.cams_embeds = nn.Parameter(torch.empty(num_cams, embed_dims))
        self.can_bus_mlp = nn.Sequential(
            nn.Linear(18, embed_dims // 2),
            nn.ReLU(inplace=True),
            nn.Linear(embed_dims // 2, embed_dims),
            nn.ReLU(inplace=True),
        )
        if can_bus_norm:
            self.can_bus_mlp.add_module('norm', nn.LayerNorm(embed_dims))
        self._reset_embeddings()

    def _reset_embeddings(self) -> None:
        nn.init.normal_(self.level_embeds)
        nn.init.normal_(self.cams_embeds)

    def init_weights(self) -> None:
        """VAD's init: xavier on every matrix, then the attentions' own init,
        normal embeddings, xavier CAN-bus MLP."""
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)
        deformable = (PaverMSDeformableAttention3D, PaverTemporalSelfAttention)
        for m in self.modules():
            if isinstance(m, deformable):
                m.init_weights()
        self._reset_embeddings()
        xavier_init(self.can_bus_mlp, distribution='uniform', bias=0.)
        self._is_init = True

    def compute_shift(self, img_metas: List[dict], bev_h: int, bev_w: int,
                      grid_length: Tuple[float, float]) -> np.ndarray:
        """Ego-motion shift of the BEV grid, VAD's formula (float64).

        Args:
            img_metas (list[dict]): Each with ``can_bus`` (18,).
            bev_h (int): Rows. bev_w (int): Columns.
            grid_length (tuple[float, float]): Cell size (dy, dx), metres.

        Returns:
            np.ndarray: (B, 2) shift (x, y) in normalised grid units.
        """
        can_bus = np.stack(
            [np.asarray(m['can_bus'], dtype=np.float64) for m in img_metas])
        delta_x, delta_y = can_bus[:, 0], can_bus[:, 1]
        ego_angle = can_bus[:, -2] / np.pi * 180
        translation_length = np.sqrt(delta_x**2 + delta_y**2)
        translation_angle = np.arctan2(delta_y, delta_x) / np.pi * 180
        bev_angle = ego_angle - translation_angle
        shift_y = translation_length * np.cos(
            bev_angle / 180 * np.pi) / grid_length[0] / bev_h
        shift_x = translation_length * np.sin(
            bev_angle / 180 * np.pi) / grid_length[1] / bev_w
        return np.stack([shift_x * self.use_shift, shift_y * self.use_shift],
                        -1)

    def get_bev_features(self, mlvl_feats: Sequence[Tensor],
                         bev_queries: Tensor, bev_h: int, bev_w: int,
                         grid_length: Tuple[float, float], bev_pos: Tensor,
                         img_metas: List[dict]) -> Tensor:
        """Encode the BEV from multi-camera features.

        Args:
            mlvl_feats (Sequence[Tensor]): FPN levels, each (B, N, C, h, w).
            bev_queries (Tensor): Learned queries (H * W, C).
            bev_h (int): Rows H (y). bev_w (int): Columns W (x).
            grid_length (tuple[float, float]): (dy, dx) metres per cell.
            bev_pos (Tensor): Positional encoding (B, C, H, W).
            img_metas (list[dict]): Per sample ``can_bus`` (18,),
                ``lidar2img`` (N, 4, 4) for the network input images and
                ``img_shape`` (padded (H, W) or one per camera).

        Returns:
            Tensor: BEV features (B, H * W, C), ``q = row * W + col``.
        """
        bs = mlvl_feats[0].shape[0]
        if len(img_metas) != bs:
            raise ValueError(f'PaverPerceptionTransformer: {len(img_metas)} '
                             f'img_metas for a batch of {bs}')
        if len(mlvl_feats) > self.num_feature_levels:
            raise ValueError(
                f'PaverPerceptionTransformer: {len(mlvl_feats)} feature '
                f'levels but level_embeds has {self.num_feature_levels} rows')
        device = bev_queries.device
        bev_queries = bev_queries.unsqueeze(0).repeat(bs, 1, 1)  # (B, Q, C)
        bev_pos = bev_pos.flatten(2).permute(0, 2, 1)  # (B, Q, C)

        shift = bev_queries.new_tensor(
            self.compute_shift(img_metas, bev_h, bev_w, grid_length))
        for i, m in enumerate(img_metas):
            if np.asarray(m['can_bus']).shape != (18, ):
                raise ValueError(
                    f'PaverPerceptionTransformer: img_metas[{i}]["can_bus"] '
                    f'has shape {np.asarray(m["can_bus"]).shape}, expected '
                    '(18,)')
        can_bus = bev_queries.new_tensor(
            np.stack([np.asarray(m['can_bus'], np.float64)
                      for m in img_metas]))
        can_bus = self.can_bus_mlp(can_bus)[:, None, :]
        bev_queries = bev_queries + can_bus * self.use_can_bus

        feat_flatten, spatial_shapes = [], []
        for lvl, feat in enumerate(mlvl_feats):
            _, num_cam, _, h, w = feat.shape
            if num_cam != self.num_cams:
                raise ValueError(
                    f'PaverPerceptionTransformer: level {lvl} features have '
                    f'{num_cam} cameras, cams_embeds has {self.num_cams}')
            feat = feat.flatten(3).permute(1, 0, 3, 2)  # (N, B, hw, C)
            if self.use_cams_embeds:
                feat = feat + self.cams_embeds[:, None, None, :].to(feat.dtype)
            feat = feat + self.level_embeds[None, None, lvl:lvl + 1, :].to(
                feat.dtype)
            spatial_shapes.append((h, w))
            feat_flatten.append(feat)
        feat_flatten = torch.cat(feat_flatten, 2).permute(0, 2, 1, 3)
        spatial_shapes = torch.as_tensor(
            spatial_shapes, dtype=torch.long, device=device)
        level_start_index = torch.cat((spatial_shapes.new_zeros(
            (1, )), spatial_shapes.prod(1).cumsum(0)[:-1]))

        lidar2img = []
        for i, m in enumerate(img_metas):
            l2i = np.asarray(m['lidar2img'], dtype=np.float64)
            if l2i.shape != (self.num_cams, 4, 4):
                raise ValueError(
                    f'PaverPerceptionTransformer: img_metas[{i}]["lidar2img"]'
                    f' has shape {l2i.shape}, expected ({self.num_cams}, 4, '
                    '4)')
            lidar2img.append(l2i)
        # float64 -> float32 exactly as VAD's new_tensor does.
        lidar2img = bev_queries.new_tensor(np.stack(lidar2img)).float()
        # Each sample normalises by its own first camera (VAD: sample 0's).
        img_hw = torch.tensor(
            [_first_camera_hw(m['img_shape']) for m in img_metas],
            dtype=torch.float32,
            device=device)

        return self.encoder(
            bev_queries,
            feat_flatten,
            bev_h=bev_h,
            bev_w=bev_w,
            bev_pos=bev_pos,
            spatial_shapes=spatial_shapes,
            level_start_index=level_start_index,
            lidar2img=lidar2img,
            img_hw=img_hw,
            shift=shift)
