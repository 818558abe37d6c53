# PAVER pretraining model with VAD-Base's encoder (hustvl/VAD
# projects/configs/VAD/VAD_base_e2e.py): ResNet-50 C3-C5 -> FPN (4 levels,
# the 4th an extra stride-2 conv on the last output) -> 6 BEVFormer layers
# on a 200 x 200 BEV (0.15 m in x, 0.3 m in y). A delta on VAD-Tiny.
_base_ = ['./paver_vad-tiny.py']

_dim_ = 256
_num_levels_ = 4
bev_h_ = 200
bev_w_ = 200

model = dict(
    img_backbone=dict(out_indices=(1, 2, 3)),
    img_neck=dict(in_channels=[512, 1024, 2048], num_outs=_num_levels_),
    pts_bbox_head=dict(
        bev_h=bev_h_,
        bev_w=bev_w_,
        positional_encoding=dict(row_num_embed=bev_h_, col_num_embed=bev_w_),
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
                ])))))
