# PAVER pretraining of VAD-Base's BEV encoder (ResNet-50 C3-C5, 4-level FPN,
# 6 encoder layers, 200 x 200 BEV, images scaled 0.8 to 1280 x 720 and padded
# to 1280 x 736). Same recipe: 28,130 / 16 = 1,759 iterations per epoch.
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
            _delete_=True, type='Pretrained',
            checkpoint='torchvision://resnet50')))

_pc_range_ = [-15.0, -30.0, -2.0, 15.0, 30.0, 2.0]
_bev_size_ = (200, 200)
_target_steps_ = [
    dict(type='LoadPointsFromFile', coord_type='LIDAR', load_dim=5, use_dim=5),
    dict(type='LidarEvidenceTransform', point_cloud_range=_pc_range_,
         bev_hw=_bev_size_),
]
_image_steps_ = [
    dict(type='LoadMultiViewImageFromFiles', num_views=6),
    dict(type='PaverMultiViewScalePad', scale=0.8, size_divisor=32),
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
