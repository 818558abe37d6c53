# The README's main job: VAD-Tiny's encoder and the 10K head, pretrained on
# the built-in demo (tools/create_demo_data.py -> data/paver_demo, converted
# by tools/create_data.py) for one epoch on CPU, validated on other scenes.
# 2 training scenes x 4 keyframes / 1 sample per iteration = 8 iterations;
# validation: 2 other scenes x 3 keyframes = 6 samples. At VAD-Tiny's real
# input size (6 x 640 x 384) that is a few minutes on 2 cores.
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']

# Offline demo: no ImageNet download, the backbone starts from scratch.
model = dict(img_backbone=dict(init_cfg=None))

data_root = 'data/paver_demo/'
_demo_loader_ = dict(batch_size=1, num_workers=0, persistent_workers=False)
train_dataloader = dict(
    _demo_loader_,
    dataset=dict(
        data_root=data_root, ann_file='vad_nuscenes_infos_temporal_train.pkl'))
val_dataloader = dict(
    _demo_loader_,
    dataset=dict(
        data_root=data_root, ann_file='vad_nuscenes_infos_temporal_val.pkl'))
test_dataloader = val_dataloader

# 10x the recipe's lr, so that eight iterations visibly lower the loss
# (measured on the four-scene demo, tools/run_demo.sh: loss 1.30 -> 0.87 and
# val risk BCE 0.65 on the other scenes, against 1.30 -> 1.22 and 0.96 with
# 5e-5; the constant mean-target predictor scores 0.059 there, so eight
# iterations do not learn the targets, they show the loop runs).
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
# Every 4th iteration (twice in the epoch's 8) and every 10th validation
# batch (the first) (the base's hook, same grid).
custom_hooks = [
    dict(hook, interval=4, val_interval=10) for hook in _base_.custom_hooks
]
log_processor = dict(window_size=1)
randomness = dict(seed=0)
