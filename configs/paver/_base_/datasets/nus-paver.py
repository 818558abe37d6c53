# nuScenes keyframes with VAD's info files, VAD-Tiny image size and BEV grid (the
# VAD-Base config overrides both), and PAVER's sparse action targets from the LiDAR sweep.
# (Names end in '_' so that they never clash with the model _base_'s.)
dataset_type = 'PaverNuScenesDataset'
data_root = 'data/nuscenes/'
_pc_range_ = [-15.0, -30.0, -2.0, 15.0, 30.0, 2.0]
_bev_size_ = (100, 100)  # (rows along y, cols along x)
_img_scale_ = 0.4  # 1600 x 900 -> 640 x 360, padded to 640 x 384

_target_steps_ = [
    dict(type='LoadPointsFromFile', coord_type='LIDAR', load_dim=5, use_dim=5),
    dict(type='LidarEvidenceTransform', point_cloud_range=_pc_range_,
         bev_hw=_bev_size_),
]
_image_steps_ = [
    dict(type='LoadMultiViewImageFromFiles', num_views=6),
    dict(type='PaverMultiViewScalePad', scale=_img_scale_, size_divisor=32),
]
_pack_ = dict(type='PaverPack3DInputs', keys=('img', ))

train_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=False),
    dict(type='PaverActionTargets', point_cloud_range=_pc_range_),
    _pack_,
]
# Evaluation rolls out the unperturbed control families.
test_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=True),
    dict(type='PaverActionTargets', point_cloud_range=_pc_range_),
    _pack_,
]

train_dataloader = dict(
    batch_size=4,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        ann_file='vad_nuscenes_infos_temporal_train.pkl',
        pipeline=train_pipeline,
        test_mode=False))
val_dataloader = dict(
    batch_size=4,
    num_workers=4,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        ann_file='vad_nuscenes_infos_temporal_val.pkl',
        pipeline=test_pipeline,
        test_mode=True))
test_dataloader = val_dataloader

val_evaluator = dict(type='PaverMetric')
test_evaluator = val_evaluator
