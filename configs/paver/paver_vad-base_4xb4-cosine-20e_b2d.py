# PAVER pretraining of VAD-Base's BEV encoder on Bench2Drive, for
# Bench2DriveZoo's adzoo/vad/configs/VAD/VAD_base_e2e_b2d.py: VAD-Base's
# encoder (ResNet-50 C3-C5, 4-level FPN, 6 encoder layers, 200 x 200 BEV over
# x [-15, 15), y [-30, 30), images scaled 0.8 to 1280 x 720 and padded to
# 1280 x 736; the model _base_) under that config's normalisation, ImageNet
# RGB (its img_norm_cfg: to_rgb=True), with the cameras in Bench2DriveZoo's
# order (PaverB2DDataset). Export with tools/export_encoder.py --target
# vad-base-b2d.
_base_ = [
    './_base_/models/paver_vad-base.py',
    './_base_/datasets/b2d-paver.py',
    './_base_/schedules/cosine-20e.py',
    './_base_/default_runtime.py',
]

_layer_ = dict(
    # VAD_base_e2e_b2d.py's encoder layers train without dropout.
    ffn_dropout=0.0)
model = dict(
    # mmdet3d's preprocessor flips the BGR-loaded images to RGB, then
    # normalises: the same numbers as the config's NormalizeMultiviewImage.
    data_preprocessor=dict(
        mean=[123.675, 116.28, 103.53],
        std=[58.395, 57.12, 57.375],
        bgr_to_rgb=True),
    # VAD starts its backbone from ImageNet; so does PAVER's pretraining.
    img_backbone=dict(
        init_cfg=dict(
            _delete_=True,
            type='Pretrained',
            checkpoint='torchvision://resnet50')),
    pts_bbox_head=dict(
        transformer=dict(encoder=dict(transformerlayers=_layer_))))

# The model's grid and image scale for the datasets, which give them to the
# steps that leave bev_grid / scale None. The action sampler keeps the
# nuScenes defaults: on VAD's 0.15 x 0.3 m cells the K = 5 lateral queries of
# a pose hit 5 cells, as on nuScenes.
_grid_ = dict(
    dataset=dict(bev_grid=_base_.bev_grid, img_scale=_base_.img_scale))
train_dataloader = _grid_
val_dataloader = _grid_
test_dataloader = val_dataloader
