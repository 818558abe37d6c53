# Bench2Drive clips with the info files of Bench2DriveZoo's
# mmcv/datasets/prepare_B2D.py (or tools/create_b2d_data.py, which writes the
# same), and PAVER's sparse action targets from the clip's LiDAR sweeps
# (<clip>/lidar/<frame>.laz, brought into the infos' LiDAR frame by
# PaverLoadB2DPoints; docs/bench2drive.md). Cameras are fed in
# Bench2DriveZoo's order (FRONT, FRONT_LEFT, FRONT_RIGHT, BACK, BACK_LEFT,
# BACK_RIGHT), not VAD's nuScenes order.
# As in nus-paver.py: the BEV grid and the image scale are stated once in the
# model _base_; here they are None, and the experiment file fills them in.
dataset_type = 'PaverB2DDataset'
# Bench2DriveZoo's layout: data/bench2drive/v1/<clip>/..., data/infos/.
data_root = 'data/bench2drive/'

_image_steps_ = [
    dict(type='LoadMultiViewImageFromFiles', num_views=6),
    dict(type='PaverMultiViewScalePad', scale=None, size_divisor=32),
]
_target_steps_ = [
    dict(type='PaverLoadB2DPoints', coord_type='LIDAR'),
    dict(type='LidarEvidenceTransform', bev_grid=None),
]
_pack_ = dict(type='PaverPack3DInputs', keys=('img', ))

train_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=False),
    dict(type='PaverActionTargets', bev_grid=None),
    _pack_,
]
# Evaluation rolls out the unperturbed control families.
test_pipeline = _image_steps_ + _target_steps_ + [
    dict(type='ActionSampler', test_mode=True),
    dict(type='PaverActionTargets', bev_grid=None),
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
        # Relative to data_root: data/infos/b2d_infos_train.pkl.
        ann_file='../infos/b2d_infos_train.pkl',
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
        ann_file='../infos/b2d_infos_val.pkl',
        pipeline=test_pipeline,
        test_mode=True))
test_dataloader = val_dataloader

val_evaluator = dict(type='PaverMetric')
test_evaluator = val_evaluator
