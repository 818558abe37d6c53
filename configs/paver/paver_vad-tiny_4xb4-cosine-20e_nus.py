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

# The model's BEV grid and image scale into every data step and hook
# argument the other _base_ files leave None (the one place both are seen).
_from_model_ = dict(bev_grid=_base_.bev_grid, scale=_base_.img_scale)
train_pipeline = [{
    k: _from_model_.get(k) if v is None else v
    for k, v in step.items()
} for step in _base_.train_pipeline]
test_pipeline = [{
    k: _from_model_.get(k) if v is None else v
    for k, v in step.items()
} for step in _base_.test_pipeline]
custom_hooks = [{
    k: _from_model_.get(k) if v is None else v
    for k, v in hook.items()
} for hook in _base_.custom_hooks]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
