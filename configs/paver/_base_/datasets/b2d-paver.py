# Bench2Drive clips with the info files of Bench2DriveZoo's
# mmcv/datasets/prepare_B2D.py (or tools/create_b2d_data.py, which writes the
# same), and PAVER's sparse action targets from the clip's LiDAR sweeps
# (<clip>/lidar/<frame>.laz, brought into the infos' LiDAR frame by
# PaverLoadB2DPoints; docs/bench2drive.md). Cameras are fed in
# Bench2DriveZoo's order (FRONT, FRONT_LEFT, FRONT_RIGHT, BACK, BACK_LEFT,
# BACK_RIGHT), not VAD's nuScenes order. A delta on nus-paver.py: the same
# steps, loaders, sampler and metric, with the Bench2Drive dataset and its
# LiDAR loader; the steps' BEV grid and image scale are the dataset's, set
# by the experiment file from the model _base_.
_base_ = ['./nus-paver.py']

dataset_type = 'PaverB2DDataset'
# Bench2DriveZoo's layout: data/bench2drive/v1/<clip>/..., data/infos/.
data_root = 'data/bench2drive/'

_points_ = dict(type='PaverLoadB2DPoints', coord_type='LIDAR')
train_pipeline = [
    _points_ if step.type == 'PaverLoadPointsFromFile' else step
    for step in _base_.train_pipeline
]
test_pipeline = [
    _points_ if step.type == 'PaverLoadPointsFromFile' else step
    for step in _base_.test_pipeline
]

train_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        # Relative to data_root: data/infos/b2d_infos_train.pkl.
        ann_file='../infos/b2d_infos_train.pkl',
        pipeline=train_pipeline))
val_dataloader = dict(
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        ann_file='../infos/b2d_infos_val.pkl',
        pipeline=test_pipeline))
test_dataloader = val_dataloader
