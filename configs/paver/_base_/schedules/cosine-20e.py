# The paper's pretraining recipe: AdamW 5e-5 (image backbone x 0.2), weight
# decay 0.01, 500-iteration linear warmup from 1/3, cosine to 1e-3 of the base
# lr, gradient clipping at norm 35, 20 epochs, a checkpoint every epoch.
max_epochs = 20

optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(type='AdamW', lr=5e-5, weight_decay=0.01),
    paramwise_cfg=dict(custom_keys={'img_backbone': dict(lr_mult=0.2)}),
    clip_grad=dict(max_norm=35, norm_type=2))

param_scheduler = [
    dict(
        type='LinearLR',
        start_factor=1.0 / 3,
        by_epoch=False,
        begin=0,
        end=500),
    dict(
        type='CosineAnnealingLR',
        by_epoch=True,
        begin=0,
        end=max_epochs,
        T_max=max_epochs,
        eta_min_ratio=1e-3,
        convert_to_iter_based=True),
]

# EpochBasedTrainLoop that resumes an interrupted epoch where it stopped.
train_cfg = dict(
    type='PaverEpochBasedTrainLoop',
    max_epochs=max_epochs,
    val_interval=max_epochs)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')

# The recipe's total batch: 4 GPUs x 4 samples.
auto_scale_lr = dict(enable=False, base_batch_size=16)
