"""Fixtures for the model tests: a synthetic six-camera rig in VAD's camera
order and a reduced-size PAVER model config."""
import copy
import os.path as osp
from typing import Callable, List, Tuple

import numpy as np
import pytest

PROJECT_ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY_CFG = osp.join(PROJECT_ROOT, 'configs', 'paver', '_base_', 'models',
                    'paver_vad-tiny.py')
BASE_CFG = osp.join(PROJECT_ROOT, 'configs', 'paver', '_base_', 'models',
                    'paver_vad-base.py')

# Viewing direction of each camera in the LiDAR frame (+x right, +y
# forward), degrees counter-clockwise from +x, VAD's camera order.
CAM_YAWS_DEG = (90., 35., 145., 270., 215., 325.)


def make_rig(img_hw: Tuple[int, int],
             fov_deg: float = 70.,
             height: float = 0.0) -> np.ndarray:
    """lidar2img (6, 4, 4) of pinhole cameras at ``(0, 0, height)``.

    Camera frame: z along the viewing direction, x right, y down.
    """
    h, w = img_hw
    f = (w / 2) / np.tan(np.deg2rad(fov_deg) / 2)
    cam2img = np.array(
        [[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        dtype=np.float64)
    mats = []
    for yaw in np.deg2rad(CAM_YAWS_DEG):
        fwd = np.array([np.cos(yaw), np.sin(yaw), 0.])
        right = np.array([np.sin(yaw), -np.cos(yaw), 0.])
        down = np.array([0., 0., -1.])
        rot = np.stack([right, down, fwd])  # rows: cam axes in LiDAR frame
        lidar2cam = np.eye(4)
        lidar2cam[:3, :3] = rot
        lidar2cam[:3, 3] = -rot @ np.array([0., 0., height])
        mats.append(cam2img @ lidar2cam)
    return np.stack(mats)


@pytest.fixture
def make_metas() -> Callable[..., List[dict]]:
    """``make_metas(bs, img_hw, can_bus=None, fovs=None)`` -> list of
    metainfo dicts (lidar2img, img_shape per camera, can_bus (18,))."""

    def _make(bs: int,
              img_hw: Tuple[int, int],
              can_bus=None,
              fovs=None) -> List[dict]:
        metas = []
        for b in range(bs):
            fov = 70. if fovs is None else fovs[b]
            cb = np.zeros(18) if can_bus is None else np.asarray(
                can_bus[b], dtype=np.float64)
            metas.append(
                dict(
                    lidar2img=list(make_rig(img_hw, fov_deg=fov)),
                    img_shape=[tuple(img_hw)] * 6,
                    can_bus=cb))
        return metas

    return _make


@pytest.fixture(scope='session')
def small_model_cfg() -> dict:
    """The VAD-Tiny model dict at test size: ResNet-18, BEV 20 x 20,
    2 encoder layers, 64 x 96 images."""
    from mmengine import Config
    cfg = copy.deepcopy(Config.fromfile(TINY_CFG).model.to_dict())
    cfg['img_backbone'].update(depth=18)
    cfg['img_neck'].update(in_channels=[512])
    grid = dict(
        point_cloud_range=[-15., -30., -2., 15., 30., 2.], bev_hw=(20, 20))
    head = cfg['pts_bbox_head']
    head['bev_grid'] = grid
    # The encoder fills these from its grid.
    for key in ('row_num_embed', 'col_num_embed'):
        head['positional_encoding'].pop(key, None)
    head['transformer']['encoder'].pop('pc_range', None)
    head['transformer']['encoder']['num_layers'] = 2
    cfg['paver_head']['bev_grid'] = grid
    return cfg
