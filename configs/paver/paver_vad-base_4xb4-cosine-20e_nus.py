# PAVER pretraining of VAD-Base's BEV encoder (ResNet-50 C3-C5, 4-level FPN,
# 6 encoder layers, 200 x 200 BEV, images scaled 0.8 to 1280 x 720 and padded
# to 1280 x 736; all in the model _base_). Same recipe: 28,130 / 16 = 1,759
# iterations per epoch.
_base_ = [
    './_base_/models/paver_vad-base.py',
    './_base_/datasets/nus-paver.py',
    './_base_/schedules/cosine-20e.py',
    './_base_/default_runtime.py',
]

# VAD starts its backbone from ImageNet; so does PAVER's pretraining.
model = dict(
    img_backbone=dict(
        init_cfg=dict(
            _delete_=True,
            type='Pretrained',
            checkpoint='torchvision://resnet50')))

# The model's grid and image scale for the datasets, which give them to the
# steps that leave bev_grid / scale None.
_grid_ = dict(
    dataset=dict(bev_grid=_base_.bev_grid, img_scale=_base_.img_scale))
train_dataloader = _grid_
val_dataloader = _grid_
test_dataloader = val_dataloader
