"""PAVER head: corridor masking, pointwise projection, bilinear sampling at
the action centres and a small MLP predicting risk and unknown logits."""
from typing import Dict, Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmengine.dist import all_reduce, get_world_size
from mmengine.model import BaseModule
from torch import Tensor

from mmdet3d.registry import MODELS
from projects.paver.structures.bev_grid import BEVGrid, GridLike


@MODELS.register_module()
class PaverHead(BaseModule):
    """Predicts, per candidate ego state, the risk ``r`` (share of occupied
    lateral queries) and unknown share ``u`` from the BEV features.

    ``F_mask = (1 - M) * F + M * m`` with the learnable token ``m``
    (1, C, 1, 1) and the corridor mask ``M`` (B, 1, H, W), computed on a
    temporary copy (``F`` is never modified); ``z = phi(F_mask)`` sampled
    bilinearly (``align_corners=False``) at each action centre; logits
    ``g([z ; x, y, psi, v])``. Parameter totals with C = 256: 10,258
    (``proj_channels=16``, 1x1, ``hidden_channels=256``), 28,450 (32, 1x1,
    512) and 93,986 (32, 3x3, 512).

    Args:
        bev_grid (dict | BEVGrid): The grid of the BEV features,
            ``dict(point_cloud_range=(6 values, LiDAR frame, m), bev_hw=(H,
            W))``; x spans the columns, y the rows. Configs pass the model's
            ``bev_grid``.
        in_channels (int): BEV channels C. Defaults to 256.
        proj_channels (int): Projector output C_p. Defaults to 16.
        proj_kernel_size (int): Projector kernel, 1 or 3 (padding k // 2).
        hidden_channels (int): MLP hidden width. Defaults to 256.
        state_dims (int): Action-state inputs (x, y, psi, v). Defaults to 4.
        use_mask (bool): Mask the corridor (ablation: False samples the
            unmasked F; the token then gets no gradient).
        use_action_state (bool): Feed the ego-frame state to the MLP
            (ablation: False, the first layer takes C_p inputs).
        risk_weight (float): Weight of the risk BCE. Defaults to 1.
        unknown_weight (float): Weight of the unknown BCE. Defaults to 0.5;
            the reported ``loss_unknown`` already includes it.
        sync_avg_factor (bool): Average over the valid entries of the whole
            distributed batch (the entry count is all-reduced), so N
            processes give the same loss and gradients as one process with
            the N-fold batch.
        mask_token_std (float): Std of the token's normal init (ours).
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 bev_grid: GridLike,
                 in_channels: int = 256,
                 proj_channels: int = 16,
                 proj_kernel_size: int = 1,
                 hidden_channels: int = 256,
                 state_dims: int = 4,
                 use_mask: bool = True,
                 use_action_state: bool = True,
                 risk_weight: float = 1.0,
                 unknown_weight: float = 0.5,
                 sync_avg_factor: bool = True,
                 mask_token_std: float = 0.02,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        if proj_kernel_size % 2 != 1:
            raise ValueError('PaverHead: proj_kernel_size must be odd, got '
                             f'{proj_kernel_size}')
        self.in_channels = in_channels
        self.proj_channels = proj_channels
        self.state_dims = state_dims
        self.use_mask = use_mask
        self.use_action_state = use_action_state
        self.bev_grid = BEVGrid.build(bev_grid)
        self.risk_weight = risk_weight
        self.unknown_weight = unknown_weight
        self.sync_avg_factor = sync_avg_factor
        self.mask_token_std = mask_token_std
        self.mask_token = nn.Parameter(torch.zeros(1, in_channels, 1, 1))
        self.projector = nn.Conv2d(
            in_channels,
            proj_channels,
            kernel_size=proj_kernel_size,
            padding=proj_kernel_size // 2)
        mlp_in = proj_channels + (state_dims if use_action_state else 0)
        self.mlp = nn.Sequential(
            nn.Linear(mlp_in, hidden_channels), nn.ReLU(inplace=True),
            nn.Linear(hidden_channels, 2))
        nn.init.normal_(self.mask_token, std=mask_token_std)

    def init_weights(self) -> None:
        """Token from N(0, std^2); layers keep PyTorch's default init."""
        super().init_weights()
        nn.init.normal_(self.mask_token, std=self.mask_token_std)

    def mask_features(self, bev_feats: Tensor,
                      corridor_mask: Tensor) -> Tensor:
        """``(1 - M) * F + M * m`` on a new tensor.

        Args:
            bev_feats (Tensor): F, (B, C, H, W), rows y, cols x.
            corridor_mask (Tensor): M, bool or {0, 1}, (B, H, W).

        Returns:
            Tensor: F_mask (B, C, H, W); ``bev_feats`` is unchanged.
        """
        if corridor_mask.shape != (bev_feats.shape[0], *bev_feats.shape[2:]):
            raise ValueError(
                f'PaverHead: corridor_mask shape {tuple(corridor_mask.shape)}'
                f' does not match BEV features {tuple(bev_feats.shape)}')
        m = corridor_mask.to(bev_feats.dtype)[:, None]  # (B, 1, H, W)
        return (1 - m) * bev_feats + m * self.mask_token.to(bev_feats.dtype)

    def centers_to_grid(self, centers: Tensor) -> Tensor:
        """Metric LiDAR (x, y) -> ``grid_sample`` coordinates in [-1, 1].

        :meth:`BEVGrid.to_grid_sample`: ``gx = (x - x_min) / (x_max - x_min)
        * 2 - 1``, same for y; with ``align_corners=False`` -1 and 1 are the
        outer edges of the grid.

        Args:
            centers (Tensor): LiDAR frame x, y, metres, shape (..., 2).

        Returns:
            Tensor: (..., 2) ``(gx, gy)``, the dtype of ``centers``.
        """
        gx, gy = self.bev_grid.to_grid_sample(centers[..., 0], centers[..., 1])
        return torch.stack([gx, gy], -1)

    def forward(
            self,
            bev_feats: Tensor,
            centers: Tensor,
            states: Tensor,
            corridor_mask: Optional[Tensor] = None) -> Tuple[Tensor, Tensor]:
        """Risk and unknown logits per action state.

        Args:
            bev_feats (Tensor): F, (B, C, H, W) on ``bev_grid``, rows y,
                cols x.
            centers (Tensor): Action centres, LiDAR frame, metres,
                (B, S, T, 2).
            states (Tensor): Ego-frame states (x, y, psi, v) [m, m, rad,
                m/s], (B, S, T, 4).
            corridor_mask (Tensor, optional): (B, H, W) bool; required when
                ``use_mask``.

        Returns:
            tuple[Tensor, Tensor]: ``risk_logit`` and ``unknown_logit``, each
            (B, S, T).
        """
        if tuple(bev_feats.shape[2:]) != self.bev_grid.bev_hw:
            raise ValueError(
                f'PaverHead: BEV features {tuple(bev_feats.shape)} are not '
                f'on its grid {self.bev_grid} (B, C, H, W) = (B, C, '
                f'{self.bev_grid.h}, {self.bev_grid.w})')
        bs, num_s, num_t = centers.shape[:3]
        if centers.shape != (bs, num_s, num_t, 2) or \
                states.shape != (bs, num_s, num_t, self.state_dims):
            raise ValueError(
                f'PaverHead: centers {tuple(centers.shape)} / states '
                f'{tuple(states.shape)}, expected (B, S, T, 2) / (B, S, T, '
                f'{self.state_dims})')
        if self.use_mask:
            if corridor_mask is None:
                raise ValueError('PaverHead: use_mask=True needs '
                                 'corridor_mask (B, H, W)')
            feats = self.mask_features(bev_feats, corridor_mask)
        else:
            feats = bev_feats
        feats = self.projector(feats)  # (B, C_p, H, W)
        # Invalid entries may carry NaN; zero them so no NaN reaches the
        # gradients (they are excluded from the loss anyway).
        centers = torch.nan_to_num(centers, nan=0., posinf=0., neginf=0.)
        # Metric coordinates stay at >= fp32 precision even under AMP.
        dtype = torch.promote_types(feats.dtype, torch.float32)
        grid = self.centers_to_grid(centers.to(dtype)).view(
            bs, num_s * num_t, 1, 2)
        z = F.grid_sample(
            feats.to(dtype),
            grid,
            mode='bilinear',
            padding_mode='zeros',
            align_corners=False)  # (B, C_p, S*T, 1)
        z = z.squeeze(-1).transpose(1, 2)  # (B, S*T, C_p)
        if self.use_action_state:
            states = torch.nan_to_num(states, nan=0., posinf=0., neginf=0.)
            z = torch.cat(
                [z, states.reshape(bs, num_s * num_t, -1).to(z.dtype)], -1)
        logits = self.mlp(z).view(bs, num_s, num_t, 2)
        return logits[..., 0], logits[..., 1]

    def _avg_factor(self, valid: Tensor) -> Tensor:
        """Valid entries per process, averaged over the processes.

        mmengine's ``all_reduce(op='mean')`` (a no-op without a process
        group) sums, then divides by the world size. (mmdet's
        ``reduce_mean`` divides before summing, which rounds differently
        when the world size is not a power of two.)
        """
        count = valid.sum().float()  # a new tensor without grad: in place
        if self.sync_avg_factor:
            all_reduce(count, op='mean')
        # Only the all-zero case is clamped (count >= 1/world otherwise).
        return count.clamp(min=1.0 / get_world_size())

    def loss(self, risk_logit: Tensor, unknown_logit: Tensor, risk: Tensor,
             unknown: Tensor, valid: Tensor) -> Dict[str, Tensor]:
        """``BCE(r_hat, r) + 0.5 BCE(u_hat, u)`` averaged over valid entries.

        Args:
            risk_logit (Tensor): (B, S, T). unknown_logit (Tensor): (B, S, T).
            risk (Tensor): Target r in [0, 1], (B, S, T).
            unknown (Tensor): Target u in [0, 1], (B, S, T).
            valid (Tensor): Entry has in-range queries, bool (B, S, T).

        Returns:
            dict[str, Tensor]: ``loss_risk`` (weight ``risk_weight``) and
            ``loss_unknown`` (already multiplied by ``unknown_weight``).
            With no valid entry both are 0 and still backpropagate.
        """
        valid = valid.bool()
        avg = self._avg_factor(valid)
        # Targets of invalid entries may be NaN (0/0): zero them first.
        risk = torch.where(valid, risk.float(), torch.zeros_like(risk.float()))
        unknown = torch.where(valid, unknown.float(),
                              torch.zeros_like(unknown.float()))
        bce_r = F.binary_cross_entropy_with_logits(
            risk_logit.float(), risk, reduction='none')
        bce_u = F.binary_cross_entropy_with_logits(
            unknown_logit.float(), unknown, reduction='none')
        zero = bce_r.new_zeros(())
        loss_risk = torch.where(valid, bce_r, zero).sum() / avg
        loss_unknown = torch.where(valid, bce_u, zero).sum() / avg
        return dict(
            loss_risk=self.risk_weight * loss_risk,
            loss_unknown=self.unknown_weight * loss_unknown)
