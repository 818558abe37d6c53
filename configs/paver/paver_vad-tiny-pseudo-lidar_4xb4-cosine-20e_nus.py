# Pseudo-LiDAR target source (docs/method.md section 9): the same evidence map
# and targets, built from per-camera metric depth maps unprojected into
# LiDAR-frame points instead of the measured sweep. Everything else is the
# VAD-Tiny recipe: only the PaverLoadPointsFromFile step is replaced.
# Depth files sit beside the images as ``<image name>.depth.png`` (uint16 mm of
# camera-frame z, 0 = no depth), as tools/create_demo_data.py writes them; for
# another depth source set depth_suffix / path_replace / depth_scale.
# The rays of the evidence map start at the LiDAR origin; the cameras sit
# within ~1 m of it.
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']

# stride 8: every 8th pixel row and column, at most 200 x 112 = 22,400
# points per 1600 x 900 camera, 134,400 per sample of six.
_points_ = dict(
    type='PaverPseudoLidarFromDepth',
    depth_suffix='.depth.png',
    depth_scale=0.001,
    stride=8)
train_pipeline = [
    _points_ if step.type == 'PaverLoadPointsFromFile' else step
    for step in _base_.train_pipeline
]
test_pipeline = [
    _points_ if step.type == 'PaverLoadPointsFromFile' else step
    for step in _base_.test_pipeline
]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
