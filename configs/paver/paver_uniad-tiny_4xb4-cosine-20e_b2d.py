# PAVER pretraining of Bench2DriveZoo's UniAD-Tiny BEV encoder on Bench2Drive
# (ResNet-50 C3-C5, 4-level FPN, 3 encoder layers, 100 x 100 BEV over
# [-51.2, 51.2) m, full 1600 x 900 images padded to 1600 x 928, BGR std 1;
# all in the model _base_), the paper's recipe, 4 GPUs x 4 samples. Export
# with tools/export_encoder.py --target uniad-tiny-b2d and load it in
# adzoo/uniad/configs/stage1_track_map/tiny_track_map_b2d.py (README,
# section Bench2Drive).
_base_ = [
    './_base_/models/paver_uniad-tiny-b2d.py',
    './_base_/datasets/b2d-paver.py',
    './_base_/schedules/cosine-20e.py',
    './_base_/default_runtime.py',
]

# The backbone starts from ImageNet, as in the nuScenes configs (downloads
# once through torchvision; or set a local resnet50 .pth path).
model = dict(
    img_backbone=dict(
        init_cfg=dict(
            _delete_=True,
            type='Pretrained',
            checkpoint='torchvision://resnet50')))

# Candidate motions for UniAD's 1.024 m square cells (ActionSampler
# arguments; the nuScenes defaults stay as they are for VAD's grids). The
# K = 5 lateral queries of a pose, 0.43 m apart across the 1.73 m car, fall
# into 2-4 cells here (mean about 2.8) instead of 5, so the nuScenes families
# (4 accelerations x 3 yaw rates, 12 slots) cover only 0.81 / 1.08 / 1.33 %
# of the cells at 5 / 7.5 / 10 m/s in training (paper: 2.66 %; the same
# families on VAD-Tiny's grid: 2.2 / 2.7 / 2.7 %). Seven yaw rates, the
# nuScenes three plus +-0.3 and +-0.45 rad/s (2.3 / 3.4 m/s^2 lateral at
# 5 / 7.5 m/s: the junction turns Bench2Drive's routes are full of), each
# family once in 4 x 7 = 28 slots, give 1.68 / 2.39 / 3.01 % (evaluation,
# no noise: 1.60 / 2.16 / 2.84 %), all ahead of the car and in range,
# measured with tools/analysis/audit_targets.py on the demo clip
# (docs/bench2drive.md, section 8). Accelerations, noise and the 6 x 0.5 s
# horizon (UniAD's planning_steps = 6) are the nuScenes ones.
_action_sampler_ = dict(
    num_slots=28, yaw_rates=(-0.45, -0.3, -0.15, 0.0, 0.15, 0.3, 0.45))

# The model's BEV grid and image scale into every data step and hook
# argument the other _base_ files leave None (the one place both are seen),
# and the sampler's arguments into both splits' ActionSampler.
_from_model_ = dict(bev_grid=_base_.bev_grid, scale=_base_.img_scale)
train_pipeline = [
    dict({k: _from_model_.get(k) if v is None else v
          for k, v in step.items()},
         **(_action_sampler_ if step['type'] == 'ActionSampler' else {}))
    for step in _base_.train_pipeline
]
test_pipeline = [
    dict({k: _from_model_.get(k) if v is None else v
          for k, v in step.items()},
         **(_action_sampler_ if step['type'] == 'ActionSampler' else {}))
    for step in _base_.test_pipeline
]
custom_hooks = [{
    k: _from_model_.get(k) if v is None else v
    for k, v in hook.items()
} for hook in _base_.custom_hooks]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
