"""Device dispatch for multi-scale deformable attention.

mmcv's CUDA kernel is used whenever the tensors live on a CUDA device; on CPU
the pure-PyTorch reference (``grid_sample`` based) is used. The CUDA path runs
in float32 with autocast disabled because, as VAD notes, the half-precision
kernel is unstable (it sums many products); VAD casts to fp32 for the same
reason (``MultiScaleDeformableAttnFunction_fp32``).
"""
import torch
from torch import Tensor


def ms_deform_attn(value: Tensor,
                   spatial_shapes: Tensor,
                   level_start_index: Tensor,
                   sampling_locations: Tensor,
                   attention_weights: Tensor,
                   im2col_step: int = 64) -> Tensor:
    """Multi-scale deformable attention on whichever device the inputs are.

    Args:
        value (Tensor): Projected values, shape
            (B, num_keys, num_heads, embed_dims // num_heads).
        spatial_shapes (Tensor): (h, w) of each level, long, shape (L, 2).
        level_start_index (Tensor): Start of each level in ``num_keys``,
            long, shape (L,).
        sampling_locations (Tensor): Normalised (x, y) in [0, 1] (top-left
            (0, 0)), shape (B, num_queries, num_heads, L, num_points, 2).
        attention_weights (Tensor): Softmaxed weights, shape
            (B, num_queries, num_heads, L, num_points).
        im2col_step (int): CUDA kernel batching step.

    Returns:
        Tensor: Attended values, shape (B, num_queries, embed_dims), float32
        on CUDA, the input dtype on CPU.
    """
    if value.is_cuda:
        from mmcv.ops.multi_scale_deform_attn import \
            MultiScaleDeformableAttnFunction
        with torch.autocast(device_type='cuda', enabled=False):
            return MultiScaleDeformableAttnFunction.apply(
                value.float().contiguous(), spatial_shapes, level_start_index,
                sampling_locations.float().contiguous(),
                attention_weights.float().contiguous(), im2col_step)
    from mmcv.ops.multi_scale_deform_attn import \
        multi_scale_deformable_attn_pytorch
    return multi_scale_deformable_attn_pytorch(value, spatial_shapes,
                                               sampling_locations,
                                               attention_weights)
