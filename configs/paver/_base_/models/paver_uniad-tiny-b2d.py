# PAVER pretraining model with Bench2DriveZoo's UniAD-Tiny encoder
# (Thinklab-SJTU/Bench2DriveZoo adzoo/uniad/configs/stage1_track_map/
# tiny_track_map_b2d.py; stage2_e2e/tiny_e2e_b2d.py builds the same encoder):
# ResNet-50 C3-C5 -> FPN (4 levels, the 4th an extra stride-2 conv on the
# last output) -> 3 BEVFormer layers (spatial cross-attention over 4 levels,
# 8 points; temporal self-attention over 1 level) on a 100 x 100 BEV over
# x, y in [-51.2, 51.2) m (1.024 m square cells), images at the full
# 1600 x 900, padded to 1600 x 928. A delta on VAD-Tiny: the encoder blocks
# and their parameter names are the same (docs/bench2drive.md).
_base_ = ['./paver_vad-tiny.py']

# UniAD-Tiny's point_cloud_range; z in [-5, 3) places the 4 pillar points.
point_cloud_range = [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0]
# The one BEV grid (a base's values are fixed when it is read, so the model
# parts that take the grid are given this one).
bev_grid = dict(point_cloud_range=point_cloud_range, bev_hw=(100, 100))
# No RandomScaleImageMultiViewImage in UniAD's pipeline: 1600 x 900, padded
# to a multiple of 32 (PadMultiViewImage, size_divisor=32) -> 1600 x 928.
img_scale = 1.0
_dim_ = 256
_num_levels_ = 4

model = dict(
    # UniAD-Tiny's img_norm_cfg: BGR, mean (103.53, 116.28, 123.675), std 1,
    # to_rgb=False; the VAD-Tiny base's preprocessor already is that.
    img_backbone=dict(out_indices=(1, 2, 3)),
    img_neck=dict(in_channels=[512, 1024, 2048], num_outs=_num_levels_),
    pts_bbox_head=dict(
        bev_grid=bev_grid,
        transformer=dict(
            encoder=dict(
                num_layers=3,
                transformerlayers=dict(
                    attn_cfgs=[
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
                    ],
                    # UniAD-Tiny's encoder layers train without dropout.
                    ffn_dropout=0.0)))),
    paver_head=dict(bev_grid=bev_grid))
