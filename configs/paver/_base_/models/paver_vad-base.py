# PAVER pretraining model with VAD-Base's encoder (hustvl/VAD
# projects/configs/VAD/VAD_base_e2e.py): ResNet-50 C3-C5 -> FPN (4 levels,
# the 4th an extra stride-2 conv on the last output) -> 6 BEVFormer layers
# on a 200 x 200 BEV (0.15 m in x, 0.3 m in y) over VAD-Tiny's range, images
# scaled 0.8. A delta on VAD-Tiny.
_base_ = ['./paver_vad-tiny.py']

# VAD-Tiny's grid at twice the resolution; the model parts that take the
# grid are given this one (a base's values are fixed when it is read).
bev_grid = dict(_base_.bev_grid, bev_hw=(200, 200))
# 1600 x 900 -> 1280 x 720, padded to 1280 x 736.
img_scale = 0.8
_dim_ = 256
_num_levels_ = 4

model = dict(
    img_backbone=dict(out_indices=(1, 2, 3)),
    img_neck=dict(in_channels=[512, 1024, 2048], num_outs=_num_levels_),
    pts_bbox_head=dict(
        bev_grid=bev_grid,
        transformer=dict(
            encoder=dict(
                num_layers=6,
                transformerlayers=dict(attn_cfgs=[
                    dict(
                        type='PaverTemporalSelfAttention',
                        embed_dims=_dim_,
                        num_levels=1),
                    dict(
                        type='PaverSpatialCrossAttention',
                        embed_dims=_dim_,
                        deformable_attention=dict(
                            type='PaverMSDeformableAttention3D',
                            embed_dims=_dim_,
                            num_points=8,
                            num_levels=_num_levels_)),
                ])))),
    paver_head=dict(bev_grid=bev_grid))
