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

# The model's BEV grid and image scale into the data steps and hooks, as in
# paver_vad-tiny_4xb4-cosine-20e_nus.py.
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
