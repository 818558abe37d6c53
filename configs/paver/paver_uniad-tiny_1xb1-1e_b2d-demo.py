# UniAD-Tiny's encoder and the 10K head, pretrained on the built-in
# Bench2Drive demo clip (tools/create_b2d_demo_data.py --out
# data/paver_b2d_demo --infos data/paver_b2d_demo/infos) for one epoch on
# CPU: UniAD-Tiny's grid, backbone, FPN and encoder (its export is a
# uniad-tiny-b2d encoder, every key and shape), on images scaled 0.25.
# 3 frames / 1 sample per iteration = 3 iterations.
_base_ = ['./paver_uniad-tiny_4xb4-cosine-20e_b2d.py']

# Offline demo: no ImageNet download, the backbone starts from scratch.
model = dict(img_backbone=dict(init_cfg=None))

# The one reduction: UniAD-Tiny's full 1600 x 928 input took 97 s per CPU
# iteration on 2 cores even with the backbone frozen (the encoder's 10,000
# queries x 4 levels cost the rest), 0.25 (400 x 225, padded to 416 x 256)
# takes 37 s with the recipe's backbone training. Its export therefore
# differs from Bench2DriveZoo's config in img_scale and img_padded_size
# only, which tools/check_downstream.py names.
_demo_scale_ = 0.25
train_pipeline = [
    dict(step, scale=_demo_scale_)
    if step['type'] == 'PaverMultiViewScalePad' else step
    for step in _base_.train_pipeline
]
test_pipeline = [
    dict(step, scale=_demo_scale_)
    if step['type'] == 'PaverMultiViewScalePad' else step
    for step in _base_.test_pipeline
]

data_root = 'data/paver_b2d_demo/'
_demo_loader_ = dict(batch_size=1, num_workers=0, persistent_workers=False)
train_dataloader = dict(
    _demo_loader_,
    dataset=dict(
        data_root=data_root,
        ann_file='infos/b2d_infos_train.pkl',
        pipeline=train_pipeline))
val_dataloader = dict(
    _demo_loader_,
    dataset=dict(
        data_root=data_root,
        ann_file='infos/b2d_infos_val.pkl',
        pipeline=test_pipeline))
test_dataloader = val_dataloader

# 10x the recipe's lr, as the nuScenes demo.
optim_wrapper = dict(optimizer=dict(lr=5e-4))

max_epochs = 1
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
# The recipe's 500-iteration warmup is longer than the demo: warm up over 2.
param_scheduler = [
    dict(
        type='LinearLR', start_factor=1.0 / 3, by_epoch=False, begin=0, end=2),
    dict(
        type='CosineAnnealingLR',
        by_epoch=True,
        begin=0,
        end=max_epochs,
        T_max=max_epochs,
        eta_min_ratio=1e-3,
        convert_to_iter_based=True),
]
default_hooks = dict(logger=dict(interval=1))
# Every 10th iteration and validation batch (the base's hook, same grid).
custom_hooks = [
    dict(hook, interval=10, val_interval=10) for hook in _base_.custom_hooks
]
log_processor = dict(window_size=1)
randomness = dict(seed=0)
