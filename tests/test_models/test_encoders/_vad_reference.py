"""VAD's encoder attentions written step by step as VAD's code does them
(hustvl/VAD projects/mmdet3d_plugin/VAD/modules/{temporal_self_attention,
spatial_cross_attention,encoder}.py), including the batch coupling
(``value[:bs]`` in temporal self-attention, sample 0's camera mask in spatial
cross-attention). Test-only: it borrows the weights of the PAVER modules so
outputs can be compared."""
import numpy as np
import torch
from mmcv.ops.multi_scale_deform_attn import \
    multi_scale_deformable_attn_pytorch


def vad_point_sampling(ref_3d, pc_range, img_metas):
    """VAD ``BEVFormerEncoder.point_sampling`` (repeat + matmul)."""
    lidar2img = ref_3d.new_tensor(
        np.asarray([m['lidar2img'] for m in img_metas]))
    ref = ref_3d.clone()
    ref[..., 0:1] = ref[..., 0:1] * (pc_range[3] - pc_range[0]) + pc_range[0]
    ref[..., 1:2] = ref[..., 1:2] * (pc_range[4] - pc_range[1]) + pc_range[1]
    ref[..., 2:3] = ref[..., 2:3] * (pc_range[5] - pc_range[2]) + pc_range[2]
    ref = torch.cat((ref, torch.ones_like(ref[..., :1])), -1)
    ref = ref.permute(1, 0, 2, 3)
    d, b, q = ref.shape[:3]
    n = lidar2img.size(1)
    ref = ref.view(d, b, 1, q, 4).repeat(1, 1, n, 1, 1).unsqueeze(-1)
    lidar2img = lidar2img.view(1, b, n, 1, 4, 4).repeat(d, 1, 1, q, 1, 1)
    cam = torch.matmul(lidar2img.float(), ref.float()).squeeze(-1)
    eps = 1e-5
    mask = cam[..., 2:3] > eps
    cam = cam[..., 0:2] / torch.maximum(cam[..., 2:3],
                                        torch.ones_like(cam[..., 2:3]) * eps)
    cam[..., 0] /= img_metas[0]['img_shape'][0][1]
    cam[..., 1] /= img_metas[0]['img_shape'][0][0]
    mask = (
        mask & (cam[..., 1:2] > 0.0) & (cam[..., 1:2] < 1.0)
        & (cam[..., 0:1] < 1.0) & (cam[..., 0:1] > 0.0))
    return cam.permute(2, 1, 3, 0, 4), mask.permute(2, 1, 3, 0, 4).squeeze(-1)


def vad_tsa(tsa, query, query_pos, reference_points, spatial_shapes):
    """VAD ``TemporalSelfAttention.forward`` with no previous BEV."""
    bs, len_bev, c = query.shape
    value = torch.stack([query, query], 1).reshape(bs * 2, len_bev, c)
    identity = query
    query = query + query_pos
    query = torch.cat([value[:bs], query], -1)  # VAD's coupling for bs > 1
    value = tsa.value_proj(value).reshape(bs * 2, len_bev, tsa.num_heads, -1)
    h, lv, p = tsa.num_heads, tsa.num_levels, tsa.num_points
    offs = tsa.sampling_offsets(query).view(bs, len_bev, h, 2, lv, p, 2)
    aw = tsa.attention_weights(query).view(bs, len_bev, h, 2, lv * p)
    aw = aw.softmax(-1).view(bs, len_bev, h, 2, lv, p)
    aw = aw.permute(0, 3, 1, 2, 4, 5).reshape(bs * 2, len_bev, h, lv, p)
    offs = offs.permute(0, 3, 1, 2, 4, 5, 6).reshape(bs * 2, len_bev, h, lv, p,
                                                     2)
    norm = torch.stack([spatial_shapes[..., 1], spatial_shapes[..., 0]], -1)
    loc = reference_points[:, :, None, :, None, :] + \
        offs / norm[None, None, None, :, None, :]
    out = multi_scale_deformable_attn_pytorch(value, spatial_shapes, loc, aw)
    out = out.permute(1, 2, 0).view(len_bev, c, bs, 2).mean(-1)
    out = tsa.output_proj(out.permute(2, 0, 1))
    return tsa.dropout(out) + identity


def vad_msda3d(attn, query, value, reference_points, spatial_shapes):
    """VAD ``MSDeformableAttention3D.forward`` (batch first)."""
    bs, nq, _ = query.shape
    nv = value.shape[1]
    h, lv, p = attn.num_heads, attn.num_levels, attn.num_points
    value = attn.value_proj(value).view(bs, nv, h, -1)
    offs = attn.sampling_offsets(query).view(bs, nq, h, lv, p, 2)
    aw = attn.attention_weights(query).view(bs, nq, h, lv * p).softmax(-1)
    aw = aw.view(bs, nq, h, lv, p)
    norm = torch.stack([spatial_shapes[..., 1], spatial_shapes[..., 0]], -1)
    _, _, nz, xy = reference_points.shape
    ref = reference_points[:, :, None, None, None, :, :]
    offs = offs / norm[None, None, None, :, None, :]
    offs = offs.view(bs, nq, h, lv, p // nz, nz, xy)
    loc = (ref + offs).view(bs, nq, h, lv, p, xy)
    return multi_scale_deformable_attn_pytorch(value, spatial_shapes, loc, aw)


def vad_sca(sca, query, value, reference_points_cam, bev_mask, spatial_shapes):
    """VAD ``SpatialCrossAttention.forward`` (sample 0's mask for all)."""
    inp_residual = query
    slots = torch.zeros_like(query)
    bs, nq, c = query.shape
    d = reference_points_cam.size(3)
    indexes = [m[0].sum(-1).nonzero().squeeze(-1) for m in bev_mask]
    max_len = max(len(i) for i in indexes)
    n = sca.num_cams
    q_re = query.new_zeros([bs, n, max_len, c])
    r_re = reference_points_cam.new_zeros([bs, n, max_len, d, 2])
    for j in range(bs):
        for i, ref_i in enumerate(reference_points_cam):
            idx = indexes[i]
            q_re[j, i, :len(idx)] = query[j, idx]
            r_re[j, i, :len(idx)] = ref_i[j, idx]
    _, l, _, _ = value.shape
    value = value.permute(2, 0, 1, 3).reshape(bs * n, l, c)
    out = vad_msda3d(sca.deformable_attention, q_re.view(bs * n, max_len,
                                                         c), value,
                     r_re.view(bs * n, max_len, d, 2),
                     spatial_shapes).view(bs, n, max_len, c)
    for j in range(bs):
        for i, idx in enumerate(indexes):
            slots[j, idx] += out[j, i, :len(idx)]
    count = (bev_mask.sum(-1) > 0).permute(1, 2, 0).sum(-1)
    count = torch.clamp(count, min=1.0)
    slots = sca.output_proj(slots / count[..., None])
    return sca.dropout(slots) + inp_residual
