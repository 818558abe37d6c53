"""BEVFormer encoder: reference points, camera projection, layer stack
(VAD's ``BEVFormerEncoder``)."""
import copy
from typing import Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn
from mmengine.model import BaseModule
from torch import Tensor

from mmdet3d.registry import MODELS


@MODELS.register_module()
class PaverBEVFormerEncoder(BaseModule):
    """Stack of :class:`PaverBEVFormerLayer` with BEVFormer's geometry.

    State-dict keys: ``layers.{i}.*`` (no parameters of its own).

    Geometry (VAD, LiDAR frame, +x right, +y forward, +z up):
      * query ``q = row * W + col`` sits at ``x = x_min + (col + 0.5) dx``,
        ``y = y_min + (row + 0.5) dy``; its pillar has
        ``num_points_in_pillar`` points at ``z = z_min + (k + 0.5) / D * Z``
        (VAD: ``linspace(0.5, Z - 0.5, D) / Z`` with ``Z = z_max - z_min``);
      * a point is visible in a camera iff its depth > 1e-5 and its pixel,
        divided by the *first camera's* ``img_shape`` (the padded shape),
        lies strictly inside (0, 1) on both axes;
      * the temporal reference points are shifted in place by the ego-motion
        shift, and VAD then stacks the (shifted) tensor twice even with no
        previous BEV (a kept VAD bug: ``shift_ref_2d = ref_2d`` without a
        copy). With a single-frame queue the shift is zero.

    Args:
        transformerlayers (dict | Sequence[dict]): Layer config(s).
        num_layers (int): Number of layers (3 Tiny, 6 Base).
        pc_range (Sequence[float]): (x_min, y_min, z_min, x_max, y_max,
            z_max), metres, LiDAR frame; :class:`PaverBEVEncoder` fills it
            from its ``bev_grid``.
        num_points_in_pillar (int): Pillar points D. Defaults to 4.
        return_intermediate (bool): Return every layer's output stacked.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 transformerlayers: Union[dict, Sequence[dict]],
                 num_layers: int,
                 pc_range: Sequence[float],
                 num_points_in_pillar: int = 4,
                 return_intermediate: bool = False,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        if isinstance(transformerlayers, dict):
            transformerlayers = [
                copy.deepcopy(transformerlayers) for _ in range(num_layers)
            ]
        if len(transformerlayers) != num_layers:
            raise ValueError(f'PaverBEVFormerEncoder: {len(transformerlayers)}'
                             f' layer configs for num_layers={num_layers}')
        if len(pc_range) != 6:
            raise ValueError(f'PaverBEVFormerEncoder: pc_range must have 6 '
                             f'values, got {pc_range}')
        self.layers = nn.ModuleList(
            [MODELS.build(cfg) for cfg in transformerlayers])
        self.num_layers = num_layers
        self.embed_dims = self.layers[0].embed_dims
        self.pc_range = tuple(float(v) for v in pc_range)
        self.num_points_in_pillar = num_points_in_pillar
        self.return_intermediate = return_intermediate

    @staticmethod
    def get_reference_points_3d(bev_h: int, bev_w: int, height: float,
                                num_points_in_pillar: int, bs: int,
                                device: torch.device,
                                dtype: torch.dtype) -> Tensor:
        """Pillar points of every BEV cell, normalised to [0, 1]^3.

        Returns:
            Tensor: (x, y, z) / range, shape (B, D, H * W, 3); x from the
            column, y from the row, ``q = row * W + col``.
        """
        d = num_points_in_pillar
        zs = torch.linspace(
            0.5, height - 0.5, d, dtype=dtype, device=device).view(
                -1, 1, 1).expand(d, bev_h, bev_w) / height
        xs = torch.linspace(
            0.5, bev_w - 0.5, bev_w, dtype=dtype, device=device).view(
                1, 1, bev_w).expand(d, bev_h, bev_w) / bev_w
        ys = torch.linspace(
            0.5, bev_h - 0.5, bev_h, dtype=dtype, device=device).view(
                1, bev_h, 1).expand(d, bev_h, bev_w) / bev_h
        ref_3d = torch.stack((xs, ys, zs), -1).flatten(1, 2)  # (D, HW, 3)
        return ref_3d[None].repeat(bs, 1, 1, 1)

    @staticmethod
    def get_reference_points_2d(bev_h: int, bev_w: int, bs: int,
                                device: torch.device,
                                dtype: torch.dtype) -> Tensor:
        """BEV cell centres normalised to [0, 1]^2, shape (B, H * W, 1, 2),
        last dim (x, y)."""
        ref_y, ref_x = torch.meshgrid(
            torch.linspace(
                0.5, bev_h - 0.5, bev_h, dtype=dtype, device=device),
            torch.linspace(
                0.5, bev_w - 0.5, bev_w, dtype=dtype, device=device),
            indexing='ij')
        ref_2d = torch.stack(
            (ref_x.reshape(-1) / bev_w, ref_y.reshape(-1) / bev_h), -1)
        return ref_2d[None].repeat(bs, 1, 1).unsqueeze(2)

    def point_sampling(self, ref_3d: Tensor, lidar2img: Tensor,
                       img_hw: Tensor) -> Tuple[Tensor, Tensor]:
        """Project pillar points into every camera (float32, no autocast).

        Args:
            ref_3d (Tensor): (B, D, Q, 3) normalised, from
                :meth:`get_reference_points_3d`.
            lidar2img (Tensor): LiDAR -> pixel projections of the (resized,
                padded) images, shape (B, N, 4, 4).
            img_hw (Tensor): (height, width) in pixels used to normalise,
                the first camera's padded ``img_shape``, shape (B, 2).

        Returns:
            tuple[Tensor, Tensor]: ``reference_points_cam`` (N, B, Q, D, 2)
            normalised (u, v), and ``bev_mask`` (N, B, Q, D) bool.
        """
        device_type = ref_3d.device.type
        with torch.autocast(device_type=device_type, enabled=False):
            pc = self.pc_range
            ref = ref_3d.float()
            ref = torch.stack([
                ref[..., 0] * (pc[3] - pc[0]) + pc[0], ref[..., 1] *
                (pc[4] - pc[1]) + pc[1], ref[..., 2] * (pc[5] - pc[2]) + pc[2],
                torch.ones_like(ref[..., 0])
            ], -1)  # (B, D, Q, 4) metres, homogeneous
            # (B, 1, D, Q, 4, 4) @ (B, N, 1, 1, 4, 1) -> (B, N, D, Q, 4)
            cam = torch.matmul(lidar2img.float()[:, :, None, None],
                               ref[:, None, ..., None]).squeeze(-1)
            eps = 1e-5
            bev_mask = cam[..., 2:3] > eps
            uv = cam[..., 0:2] / torch.maximum(
                cam[..., 2:3],
                torch.ones_like(cam[..., 2:3]) * eps)
            hw = img_hw.float().to(uv.device)
            uv = torch.stack([
                uv[..., 0] / hw[:, None, None, None, 1],
                uv[..., 1] / hw[:, None, None, None, 0]
            ], -1)
            bev_mask = (
                bev_mask & (uv[..., 1:2] > 0.0)
                & (uv[..., 1:2] < 1.0) & (uv[..., 0:1] < 1.0)
                & (uv[..., 0:1] > 0.0))
            # (B, N, D, Q, .) -> (N, B, Q, D, .)
            uv = uv.permute(1, 0, 3, 2, 4)
            bev_mask = bev_mask.squeeze(-1).permute(1, 0, 3, 2)
        return uv, bev_mask

    def forward(self,
                bev_query: Tensor,
                value: Tensor,
                bev_h: int,
                bev_w: int,
                bev_pos: Tensor,
                spatial_shapes: Tensor,
                level_start_index: Tensor,
                lidar2img: Tensor,
                img_hw: Tensor,
                shift: Tensor,
                prev_bev: Optional[Tensor] = None) -> Tensor:
        """Encode BEV queries from camera features.

        Args:
            bev_query (Tensor): (B, Q, C), Q = bev_h * bev_w.
            value (Tensor): Camera features with camera and level embeddings,
                (N, sum_l h_l w_l, B, C).
            bev_h (int): Rows H (y). bev_w (int): Columns W (x).
            bev_pos (Tensor): Positional encoding (B, Q, C).
            spatial_shapes (Tensor): (L, 2) long. level_start_index: (L,).
            lidar2img (Tensor): (B, N, 4, 4). img_hw (Tensor): (B, 2).
            shift (Tensor): Ego-motion shift of the BEV grid in normalised
                units (x, y), shape (B, 2).
            prev_bev (Tensor, optional): Must be None (single-frame queue).

        Returns:
            Tensor: (B, Q, C), or (num_layers, B, Q, C) with
            ``return_intermediate``.
        """
        if prev_bev is not None:
            raise NotImplementedError(
                'PaverBEVFormerEncoder: PAVER pretrains with a single-frame '
                'queue; a previous BEV is not supported')
        bs = bev_query.shape[0]
        ref_3d = self.get_reference_points_3d(
            bev_h, bev_w, self.pc_range[5] - self.pc_range[2],
            self.num_points_in_pillar, bs, bev_query.device, bev_query.dtype)
        ref_2d = self.get_reference_points_2d(bev_h, bev_w, bs,
                                              bev_query.device,
                                              bev_query.dtype)
        reference_points_cam, bev_mask = self.point_sampling(
            ref_3d, lidar2img, img_hw)
        # VAD shifts ref_2d in place and then uses it for both queue
        # entries, so the shift applies even without a previous BEV.
        ref_2d = ref_2d + shift[:, None, None, :].to(ref_2d.dtype)
        hybrid_ref_2d = torch.stack([ref_2d, ref_2d],
                                    1).reshape(bs * 2, bev_h * bev_w, 1, 2)

        output = bev_query
        intermediate = []
        for layer in self.layers:
            output = layer(
                output,
                value,
                bev_pos=bev_pos,
                ref_2d=hybrid_ref_2d,
                bev_h=bev_h,
                bev_w=bev_w,
                reference_points_cam=reference_points_cam,
                bev_mask=bev_mask,
                spatial_shapes=spatial_shapes,
                level_start_index=level_start_index,
                prev_bev=None)
            if self.return_intermediate:
                intermediate.append(output)
        if self.return_intermediate:
            return torch.stack(intermediate)
        return output
