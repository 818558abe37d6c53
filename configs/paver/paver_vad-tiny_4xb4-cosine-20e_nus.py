# PAVER pretraining of VAD-Tiny's BEV encoder on nuScenes trainval: the paper's
# recipe, 4 GPUs x 4 samples.
# 28,130 train frames / (4 x 4) per iteration = 1,759 iterations per epoch;
# 20 epochs = 35,180 iterations (the 500-iteration warmup is 1.4 % of them).
_base_ = [
    './_base_/models/paver_vad-tiny.py',
    './_base_/datasets/nus-paver.py',
    './_base_/schedules/cosine-20e.py',
    './_base_/default_runtime.py',
]

# VAD starts its backbone from ImageNet; so does PAVER's pretraining
# (downloads once through torchvision; or set a local resnet50 .pth path).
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
