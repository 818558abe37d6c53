# PAVER pretraining of GenAD's BEV encoder (wzzheng/GenAD
# projects/configs/GenAD/GenAD_config.py): VAD-Tiny's encoder (ResNet-50
# out_indices=(3,), 1 FPN level, 3 encoder layers, 100 x 100 BEV over
# x [-15, 15), y [-30, 30), images scaled 0.4) under GenAD's input
# normalisation, ImageNet RGB (its img_norm_cfg: to_rgb=True), which is the
# -rgb VAD-Tiny config's. Export with tools/export_encoder.py --target genad.
_base_ = ['./paver_vad-tiny-rgb_4xb4-cosine-20e_nus.py']
