# b2d-paver.py with candidate motions for UniAD-Tiny's 1.024 m square cells
# (ActionSampler arguments; VAD's grids keep the nuScenes defaults). The K = 5
# lateral queries of a pose, 0.43 m apart across the 1.73 m car, share 2-4 of
# these cells, so the nuScenes families (4 accelerations x 3 yaw rates, 12
# slots) cover about a third of the corridor they cover on nuScenes. Seven yaw
# rates, the nuScenes three plus +-0.3 and +-0.45 rad/s (0.45 rad/s is 2.3 /
# 3.4 m/s^2 lateral at 5 / 7.5 m/s: the junction turns Bench2Drive's routes
# are full of), each family once in 4 x 7 = 28 slots, bring the coverage close
# to the paper's (the figures and their command: docs/bench2drive.md, section
# 8). Accelerations, noise and the 6 x 0.5 s horizon (UniAD's planning_steps
# = 6) are the nuScenes ones.
_base_ = ['./b2d-paver.py']

_action_sampler_ = dict(
    num_slots=28, yaw_rates=(-0.45, -0.3, -0.15, 0.0, 0.15, 0.3, 0.45))
train_pipeline = [
    dict(step, **_action_sampler_) if step.type == 'ActionSampler' else step
    for step in _base_.train_pipeline
]
test_pipeline = [
    dict(step, **_action_sampler_) if step.type == 'ActionSampler' else step
    for step in _base_.test_pipeline
]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
