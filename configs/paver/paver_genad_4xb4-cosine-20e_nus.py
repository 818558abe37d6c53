# PAVER pretraining of GenAD's BEV encoder (wzzheng/GenAD
# projects/configs/GenAD/GenAD_config.py): VAD-Tiny's encoder (ResNet-50
# out_indices=(3,), 1 FPN level, 3 encoder layers, 100 x 100 BEV over
# x [-15, 15), y [-30, 30), images scaled 0.4) under GenAD's input
# normalisation, ImageNet RGB (its img_norm_cfg: to_rgb=True). Export with
# tools/export_encoder.py --target genad.
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']

# mmdet3d's preprocessor flips the BGR-loaded images to RGB, then
# normalises: the same numbers as GenAD's NormalizeMultiviewImage.
model = dict(
    data_preprocessor=dict(
        mean=[123.675, 116.28, 103.53],
        std=[58.395, 57.12, 57.375],
        bgr_to_rgb=True))
