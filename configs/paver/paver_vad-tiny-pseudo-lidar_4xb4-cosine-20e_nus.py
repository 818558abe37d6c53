# Pseudo-LiDAR target source (SPEC section 8): the same evidence map and targets,
# built from per-camera metric depth maps unprojected into LiDAR-frame points
# instead of the measured sweep. Everything else is the VAD-Tiny recipe.
# Depth files sit beside the images as ``<image name>.depth.png`` (uint16 mm of
# camera-frame z, 0 = no depth), as tools/create_demo_data.py writes them; for
# another depth source set depth_suffix / path_replace / depth_scale.
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']

_pc_range_ = [-15.0, -30.0, -2.0, 15.0, 30.0, 2.0]
_bev_size_ = (100, 100)
_target_steps_ = [
    # stride 8: every 8th pixel row and column, ~20k points per 1600 x 900
    # camera, ~120k per sample (~0.1 s per sample with the PNG decoding).
    dict(type='PaverPseudoLidarFromDepth', depth_suffix='.depth.png',
         depth_scale=0.001, stride=8),
    # Rays start at the LiDAR origin; the cameras sit within ~1 m of it.
    dict(type='LidarEvidenceTransform', point_cloud_range=_pc_range_,
         bev_hw=_bev_size_),
]
_image_steps_ = [
    dict(type='LoadMultiViewImageFromFiles', num_views=6),
    dict(type='PaverMultiViewScalePad', scale=0.4, size_divisor=32),
]
_pack_ = dict(type='PaverPack3DInputs', keys=('img', ))
train_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=False),
    dict(type='PaverActionTargets', point_cloud_range=_pc_range_),
    _pack_,
]
test_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=True),
    dict(type='PaverActionTargets', point_cloud_range=_pc_range_),
    _pack_,
]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
