# The README's main job: VAD-Tiny's encoder and the 10K head, pretrained on
# the built-in demo (tools/create_demo_data.py -> data/paver_demo, converted
# by tools/create_data.py) for one epoch on CPU, validated on other scenes.
# 2 training scenes x 4 keyframes / 1 sample per iteration = 8 iterations;
# validation: 2 other scenes x 3 keyframes = 6 samples. The backbone starts
# from scratch (the model _base_'s init_cfg=None): no ImageNet download.
_base_ = [
    './_base_/models/paver_vad-tiny.py',
    './_base_/datasets/nus-paver.py',
    './_base_/schedules/cosine-1e-demo.py',
    './_base_/default_runtime.py',
]

data_root = 'data/paver_demo/'
_demo_loader_ = dict(batch_size=1, num_workers=0, persistent_workers=False)
# The model's grid and image scale for the datasets, which give them to the
# steps that leave bev_grid / scale None.
_demo_data_ = dict(
    bev_grid=_base_.bev_grid, img_scale=_base_.img_scale, data_root=data_root)
train_dataloader = dict(
    _demo_loader_,
    dataset=dict(
        _demo_data_, ann_file='vad_nuscenes_infos_temporal_train.pkl'))
val_dataloader = dict(
    _demo_loader_,
    dataset=dict(_demo_data_, ann_file='vad_nuscenes_infos_temporal_val.pkl'))
test_dataloader = val_dataloader

default_hooks = dict(logger=dict(interval=1))
# Every 4th iteration (twice in the epoch's 8) and every 10th validation
# batch (the first).
custom_hooks = [
    dict(type='PaverVisualizationHook', interval=4, val_interval=10)
]
log_processor = dict(window_size=1)
randomness = dict(seed=0)
