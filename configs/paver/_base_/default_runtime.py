default_scope = 'mmdet3d'
# The PAVER subpackages that register modules (the package root registers
# nothing, so tools can import it without mmdet3d).
custom_imports = dict(
    imports=[
        'projects.paver.datasets', 'projects.paver.models',
        'projects.paver.evaluation', 'projects.paver.engine'
    ],
    allow_failed_imports=False)

default_hooks = dict(
    timer=dict(type='IterTimerHook'),
    logger=dict(type='LoggerHook', interval=50),
    param_scheduler=dict(type='ParamSchedulerHook'),
    # Written to a temporary file and renamed: a kill during a save never
    # leaves a truncated checkpoint behind. save_initial: also epoch_0.pth
    # (iter_0.pth by iteration), the model before iteration 1.
    checkpoint=dict(
        type='PaverCheckpointHook',
        interval=1,
        save_initial=True,
        backend_args=dict(backend='paver_atomic_local')),
    sampler_seed=dict(type='DistSamplerSeedHook'),
    # The random state in every checkpoint, restored on resume.
    random_state=dict(type='PaverRandomStateHook'))

env_cfg = dict(
    cudnn_benchmark=False,
    mp_cfg=dict(mp_start_method='fork', opencv_num_threads=0),
    dist_cfg=dict(backend='nccl'))

# Evidence map, corridor, targets and predictions of one sample every 500
# iterations, to <work_dir>/paver_vis and to TensorBoard, on the model's
# BEV grid.
custom_hooks = [dict(type='PaverVisualizationHook', interval=500)]
vis_backends = [
    dict(type='LocalVisBackend'),
    dict(type='TensorboardVisBackend')
]
visualizer = dict(
    type='Det3DLocalVisualizer', vis_backends=vis_backends, name='visualizer')
log_processor = dict(type='LogProcessor', window_size=50, by_epoch=True)
log_level = 'INFO'
load_from = None
resume = False
