"""Bench2Drive raw clips -> ``b2d_infos_{train,val}.pkl`` as Bench2DriveZoo
writes them (command line: ``tools/create_b2d_data.py``).

Same fields, frames and conventions as Bench2DriveZoo's
``mmcv/datasets/prepare_B2D.py``, so PAVER's dataset reads either file; users
with Bench2DriveZoo can use its own output directly. Per frame:

- ``folder`` (the clip, relative to the data root), ``town_name``,
  ``frame_idx`` (int, the anno file's number).
- ``world2ego`` (4, 4): ``LEFT2RIGHT @ world2ego_raw @ LEFT2RIGHT``.
- ``ego_yaw`` (rad, right-handed: ``pi/2 - theta``, theta the compass, NaN
  -> pi), ``ego_translation`` (x, -y, 0), ``ego_vel`` (speed, 0, 0) (m/s,
  along ego x; a missing speed is written NaN, prepare_B2D.py keeps None),
  ``ego_accel`` (a_x, -a_y, a_z), ``ego_rotation_rate`` (-angular_velocity),
  ``ego_size`` (w, l, h) m.
- ``command_far_xy``, ``command_far``, ``command_near_xy``, ``command_near``;
  ``throttle``, ``steer``, ``brake`` (from ``expert_assessment/*.npz`` as
  prepare_B2D.py reads them, else from the anno file).
- ``sensors``: per camera in :data:`B2D_CAMERA_ORDER` ``cam2ego``,
  ``intrinsic`` (3, 3), ``world2cam``, ``data_path``
  (``<folder>/camera/rgb_*/<frame>.jpg``); ``LIDAR_TOP`` ``lidar2ego``,
  ``world2lidar`` (the conversions of :mod:`~projects.paver.structures.
  carla_frames`).
- ``gt_ids``, ``gt_boxes`` (M, 9): centre in the LiDAR frame, size
  (w, l, h), yaw in mmdet3d 0.x's LiDAR box convention (``-heading - pi/2``),
  velocity (vx, vy); ``gt_names`` (CARLA type ids), ``num_points``,
  ``npc2world`` (M, 4, 4). Frames without a box are dropped, as in
  prepare_B2D.py.

Differences from prepare_B2D.py, all outside what PAVER or the encoders
read: boxes are filtered by distance and height only (its visibility filter
needs the ``depth_*`` images), and the HD map infos are not written.

Standard library, numpy and pyquaternion only.
"""
import gzip
import json
import os
import os.path as osp
import pickle
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from pyquaternion import Quaternion

from ..structures.carla_frames import (CAMERA_TO_UE4,
                                       INFO_LIDAR_TO_RIGHT_HANDED, LEFT2RIGHT,
                                       LEFT_HANDED_TO_INFO_LIDAR)
from ..structures.conventions import B2D_CAMERA_ORDER

__all__ = [
    'B2D_CAMERA_FOLDERS', 'convert_b2d_frame', 'convert_b2d_clip',
    'convert_b2d', 'find_b2d_clips', 'read_b2d_split'
]

#: Camera -> folder under ``<clip>/camera/`` (prepare_B2D.py's
#: ``CAMERA_TO_FOLDER_MAP``).
B2D_CAMERA_FOLDERS: Dict[str, str] = {
    'CAM_FRONT': 'rgb_front',
    'CAM_FRONT_LEFT': 'rgb_front_left',
    'CAM_FRONT_RIGHT': 'rgb_front_right',
    'CAM_BACK': 'rgb_back',
    'CAM_BACK_LEFT': 'rgb_back_left',
    'CAM_BACK_RIGHT': 'rgb_back_right',
}
# prepare_B2D.py's box filters: metres from the ego, metres of height.
MAX_DISTANCE, MAX_HEIGHT_GAP = 75.0, 10.0
# Bench2Drive records at 10 Hz; speeds of boxes without a speed come from
# their displacement since the previous frame (prepare_B2D.py's * 10).
FRAME_RATE = 10.0
# Bench2Drive's expert action index -> (throttle, steer, brake)
# (prepare_B2D.py's get_action).
_EXPERT_ACTIONS = ((0, 0, 1), (0.7, -0.5, 0), (0.7, -0.3, 0), (0.7, -0.2, 0),
                   (0.7, -0.1, 0), (0.7, 0, 0), (0.7, 0.1, 0), (0.7, 0.2, 0),
                   (0.7, 0.3, 0), (0.7, 0.5, 0), (0.3, -0.7, 0), (0.3, -0.5,
                                                                  0),
                   (0.3, -0.3, 0), (0.3, -0.2, 0), (0.3, -0.1, 0), (0.3, 0, 0),
                   (0.3, 0.1, 0), (0.3, 0.2, 0), (0.3, 0.3, 0), (0.3, 0.5, 0),
                   (0.3, 0.7, 0), (0, -1, 0), (0, -0.6, 0), (0, -0.3, 0),
                   (0, -0.1, 0), (1, 0, 0), (0, 0.1, 0), (0, 0.3, 0),
                   (0, 0.6, 0), (0, 1.0, 0), (0.5, -0.5, 0), (0.5, -0.3, 0),
                   (0.5, -0.2, 0), (0.5, -0.1, 0), (0.5, 0, 0), (0.5, 0.1, 0),
                   (0.5, 0.2, 0), (0.5, 0.3, 0), (0.5, 0.5, 0))
_POSE_KEYS = ('world2vehicle', 'world2ego', 'world2sign', 'world2ped')


def _matrix(anno_file: str, value: object, key: str) -> np.ndarray:
    mat = np.asarray(value, dtype=np.float64)
    if mat.shape != (4, 4) or not np.all(np.isfinite(mat)):
        raise ValueError(f'{anno_file}: {key} must be a finite 4x4 matrix, '
                         f'got shape {mat.shape}')
    return mat


def _number(value: object) -> float:
    """A CARLA reading as float; None (the speedometer or compass returned
    nothing, Bench2Drive's docs/anno.md) becomes NaN."""
    return float('nan') if value is None else float(value)


def _npc2world(npc: dict, left2right: np.ndarray) -> np.ndarray:
    """Right-handed box pose -> world, as prepare_B2D.py's get_npc2world."""
    for key in _POSE_KEYS:
        if key in npc:
            npc2world = np.linalg.inv(np.asarray(npc[key], np.float64))
            yaw = np.radians(npc['rotation'][-1])
            # Bench2Drive's docs: some actors' matrices disagree with their
            # rotation; prepare_B2D.py then trusts the rotation's yaw.
            if abs(yaw - np.arctan2(npc2world[1, 0], npc2world[0, 0])) > 0.01:
                npc2world[:3, :3] = Quaternion(
                    axis=[0, 0, 1], radians=yaw).rotation_matrix
            return left2right @ npc2world @ left2right
    npc2world = np.eye(4)
    npc2world[:3, :3] = Quaternion(
        axis=[0, 0, 1],
        radians=np.radians(npc['rotation'][-1])).rotation_matrix
    npc2world[:3, 3] = npc['location']
    return left2right @ npc2world @ left2right


def _expert_action(clip_dir: str, frame_idx: int,
                   anno: dict) -> Tuple[float, float, float]:
    """(throttle, steer, brake): the expert's action as prepare_B2D.py reads
    it (``expert_assessment/<frame - 1>.npz``), else the anno file's."""
    path = osp.join(clip_dir, 'expert_assessment',
                    f'{frame_idx - 1:05d}.npz' if frame_idx else '-0001.npz')
    if osp.isfile(path):
        action = int(np.load(path, allow_pickle=True)['arr_0'][-1])
        return _EXPERT_ACTIONS[action]
    return (float(anno.get('throttle', 0.0)), float(anno.get('steer', 0.0)),
            float(anno.get('brake', 0.0)))


def _town(folder: str) -> str:
    parts = osp.basename(osp.normpath(folder)).split('_')
    towns = [p for p in parts if p.startswith('Town')]
    return towns[0] if towns else (parts[1] if len(parts) > 1 else '')


def _ego_info(anno: dict, folder: str, frame_idx: int, clip_dir: str,
              flip: np.ndarray, anno_file: str) -> dict:
    """The frame's ego fields of the info entry (module doc), right-handed."""
    sy = float(flip[1, 1])  # the mirror of a y coordinate
    ego = anno['bounding_boxes'][0]
    world2ego = flip @ _matrix(anno_file, ego['world2ego'],
                               'bounding_boxes[0].world2ego') @ flip
    theta = _number(anno['theta'])
    info = dict(
        folder=folder,
        town_name=_town(folder),
        command_far_xy=np.array(
            [anno['x_command_far'], sy * anno['y_command_far']]),
        command_far=anno['command_far'],
        command_near_xy=np.array(
            [anno['x_command_near'], sy * anno['y_command_near']]),
        command_near=anno['command_near'],
        frame_idx=int(frame_idx),
        # compass -> right-handed yaw: CARLA yaw = compass - pi/2, and the
        # mirror negates yaws.
        ego_yaw=-np.nan_to_num(theta, nan=np.pi) + np.pi / 2,
        ego_translation=np.array([anno['x'], sy * anno['y'], 0.0]),
        ego_vel=np.array([_number(anno['speed']), 0.0, 0.0]),
        ego_accel=np.array([
            anno['acceleration'][0], sy * anno['acceleration'][1],
            anno['acceleration'][2]
        ]),
        ego_rotation_rate=-np.asarray(anno['angular_velocity'], np.float64),
        ego_size=np.array(
            [ego['extent'][1], ego['extent'][0], ego['extent'][2]]) * 2,
        world2ego=world2ego)
    (info['throttle'], info['steer'],
     info['brake']) = _expert_action(clip_dir, frame_idx, anno)
    return info


def _sensor_infos(anno: dict, folder: str, frame_idx: int, flip: np.ndarray,
                  anno_file: str) -> dict:
    """Per camera ``cam2ego``, ``intrinsic``, ``world2cam``, ``data_path``;
    ``LIDAR_TOP`` ``lidar2ego``, ``world2lidar`` (right-handed)."""
    sensors = {}
    for cam in B2D_CAMERA_ORDER:
        raw = anno['sensors'][cam]
        sensors[cam] = dict(
            cam2ego=flip @ _matrix(anno_file, raw['cam2ego'],
                                   f'sensors.{cam}.cam2ego') @ CAMERA_TO_UE4,
            intrinsic=np.asarray(raw['intrinsic'], np.float64),
            world2cam=np.linalg.inv(CAMERA_TO_UE4) @ _matrix(
                anno_file, raw['world2cam'], f'sensors.{cam}.world2cam')
            @ flip,
            data_path=osp.join(folder, 'camera', B2D_CAMERA_FOLDERS[cam],
                               f'{frame_idx:05d}.jpg'))
    raw = anno['sensors']['LIDAR_TOP']
    world2lidar = LEFT_HANDED_TO_INFO_LIDAR @ _matrix(
        anno_file, raw['world2lidar'], 'sensors.LIDAR_TOP.world2lidar') @ flip
    sensors['LIDAR_TOP'] = dict(
        lidar2ego=flip @ _matrix(anno_file, raw['lidar2ego'],
                                 'sensors.LIDAR_TOP.lidar2ego') @ flip
        @ INFO_LIDAR_TO_RIGHT_HANDED,
        world2lidar=world2lidar)
    return sensors


def _box_speed(npc: dict, centre: np.ndarray,
               last_positions: Optional[dict]) -> float:
    """A box's speed, m/s: CARLA's for vehicles, else its displacement since
    the previous kept frame (0 without one)."""
    if 'speed' not in npc:
        return 0.0
    if 'vehicle' in npc['class']:  # CARLA: only vehicles' speeds
        return float(npc['speed'])
    if last_positions and int(npc['id']) in last_positions:
        return float(
            np.linalg.norm(
                (centre - last_positions[int(npc['id'])])[:2]) * FRAME_RATE)
    return 0.0


def _box_row(npc: dict, world2lidar: np.ndarray, ego_yaw: float,
             flip: np.ndarray, last_positions: Optional[dict]) -> np.ndarray:
    """One ``gt_boxes`` row (9,): LiDAR-frame centre, size (w, l, h), yaw in
    mmdet3d 0.x's convention, velocity (vx, vy)."""
    sy = float(flip[1, 1])
    centre = np.array(
        [npc['center'][0], sy * npc['center'][1], npc['center'][2]])
    local_centre = (world2lidar @ np.append(centre, 1.0))[:3]
    if 'world2vehicle' in npc:
        world2vehicle = flip @ np.asarray(npc['world2vehicle'],
                                          np.float64) @ flip
        vehicle2lidar = world2lidar @ np.linalg.inv(world2vehicle)
        yaw = np.arctan2(vehicle2lidar[1, 0], vehicle2lidar[0, 0])
    else:
        yaw = sy * np.radians(npc['rotation'][-1]) - ego_yaw + np.pi / 2
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    speed = _box_speed(npc, centre, last_positions)
    size = np.array([npc['extent'][1], npc['extent'][0], npc['extent'][2]
                     ]) * 2  # lwh half -> wlh full
    return np.concatenate([
        local_centre, size,
        [-yaw - np.pi / 2, speed * np.cos(yaw), speed * np.sin(yaw)]
    ])


def _box_infos(anno: dict, world2lidar: np.ndarray, ego_yaw: float,
               flip: np.ndarray, last_positions: Optional[dict]) -> dict:
    """``gt_ids``, ``gt_boxes``, ``gt_names``, ``num_points`` and
    ``npc2world`` of the boxes that pass prepare_B2D.py's distance and
    height filters."""
    ego = anno['bounding_boxes'][0]
    boxes, names, ids, num_points, npc2world = [], [], [], [], []
    for npc in anno['bounding_boxes']:
        if npc['class'] == 'ego_vehicle':
            continue
        if npc['distance'] > MAX_DISTANCE or abs(
                npc['location'][2] - ego['location'][2]) > MAX_HEIGHT_GAP:
            continue
        boxes.append(_box_row(npc, world2lidar, ego_yaw, flip, last_positions))
        names.append(npc['type_id'])
        ids.append(int(npc['id']))
        num_points.append(npc.get('num_points', -1))
        npc2world.append(_npc2world(npc, flip))
    return dict(
        gt_ids=np.array(ids, dtype=np.int64),
        gt_boxes=np.stack(boxes) if boxes else np.zeros((0, 9)),
        gt_names=np.array(names),
        num_points=np.array(num_points),
        npc2world=np.stack(npc2world) if npc2world else np.zeros((0, 4, 4)))


def convert_b2d_frame(anno: dict,
                      folder: str,
                      frame_idx: int,
                      clip_dir: str = '',
                      last_positions: Optional[dict] = None,
                      anno_file: str = '',
                      left2right: np.ndarray = LEFT2RIGHT) -> dict:
    """One Bench2Drive anno dict -> one info entry (see the module doc).

    Args:
        anno (dict): The decoded ``anno/<frame>.json.gz``.
        folder (str): The clip, relative to the data root.
        frame_idx (int): The frame number.
        clip_dir (str): Absolute clip folder (for ``expert_assessment``).
        last_positions (dict, optional): Box id (int) -> right-handed world
            centre (3,) in the previous kept frame, for the speed of boxes
            CARLA gives none (walkers, props).
        anno_file (str): Named in errors.
        left2right (np.ndarray): (4, 4) the handedness flip; only the tests
            pass the identity (the mirrored conversion the frame proof must
            reject).

    Returns:
        dict: The info entry; ``gt_boxes`` is (0, 9) when no box passes the
        filters (:func:`convert_b2d_clip` then drops the frame).

    Raises:
        KeyError: naming the anno file and the missing key.
        ValueError: naming the anno file and a matrix that is not a finite
            4x4.
    """
    flip = np.asarray(left2right, np.float64)
    try:
        info = _ego_info(anno, folder, frame_idx, clip_dir, flip, anno_file)
        info['sensors'] = _sensor_infos(anno, folder, frame_idx, flip,
                                        anno_file)
        info.update(
            _box_infos(anno, info['sensors']['LIDAR_TOP']['world2lidar'],
                       info['ego_yaw'], flip, last_positions))
    except KeyError as err:
        raise KeyError(f'{anno_file}: frame {folder}/{frame_idx:05d} has no '
                       f'key {err}') from None
    return info


def _frame_number(name: str) -> int:
    return int(name.split('.')[0])


def convert_b2d_clip(data_root: str,
                     folder: str,
                     left2right: np.ndarray = LEFT2RIGHT) -> List[dict]:
    """Every frame of one clip with at least one box, in frame order.

    Raises:
        FileNotFoundError: naming the missing ``anno`` folder.
    """
    clip_dir = osp.join(data_root, folder)
    anno_dir = osp.join(clip_dir, 'anno')
    if not osp.isdir(anno_dir):
        raise FileNotFoundError(f'clip {folder}: no anno folder {anno_dir}')
    names = sorted((n for n in os.listdir(anno_dir) if n.endswith('.json.gz')),
                   key=_frame_number)
    infos, last_positions = [], {}
    for name in names:
        path = osp.join(anno_dir, name)
        with gzip.open(path, 'rt', encoding='utf-8') as f:
            anno = json.load(f)
        info = convert_b2d_frame(
            anno,
            folder,
            _frame_number(name),
            clip_dir=clip_dir,
            last_positions=last_positions,
            anno_file=path,
            left2right=left2right)
        # prepare_B2D.py carries the previous positions only across frames
        # it keeps.
        if len(info['gt_boxes']):
            lidar2world = np.linalg.inv(
                info['sensors']['LIDAR_TOP']['world2lidar'])
            centres = info['gt_boxes'][:, :3] @ lidar2world[:3, :3].T + \
                lidar2world[:3, 3]
            last_positions = dict(zip(info['gt_ids'].tolist(), centres))
            infos.append(info)
    return infos


def find_b2d_clips(data_root: str) -> List[str]:
    """Clip folders (holding ``anno/``) under ``data_root``, relative to it,
    sorted; found at any depth (Bench2Drive keeps them in ``v1/``)."""
    clips = []
    for dirpath, dirnames, _ in os.walk(data_root):
        if 'anno' in dirnames:
            clips.append(osp.relpath(dirpath, data_root))
            dirnames[:] = []  # a clip holds no clips
    return sorted(clips)


def read_b2d_split(split_file: str) -> List[str]:
    """The ``val`` folders of a Bench2DriveZoo split file
    (``data/splits/bench2drive_base_train_val_split.json``)."""
    with open(split_file) as f:
        split = json.load(f)
    if 'val' not in split:
        raise KeyError(f'{split_file}: no "val" list (found {sorted(split)})')
    return list(split['val'])


def convert_b2d(data_root: str,
                out_dir: str,
                train_folders: Sequence[str],
                val_folders: Sequence[str],
                verbose: bool = True) -> Dict[str, str]:
    """Write ``b2d_infos_train.pkl`` and ``b2d_infos_val.pkl`` (plain lists
    of info dicts, as prepare_B2D.py writes them).

    Args:
        data_root (str): Bench2Drive root (the folders are relative to it).
        out_dir (str): Where the info files go (created).
        train_folders, val_folders (Sequence[str]): Clips of each split.
        verbose (bool): Print one line per split.

    Returns:
        dict: split -> path of the written file.
    """
    os.makedirs(out_dir, exist_ok=True)
    written = {}
    for split, folders in (('train', train_folders), ('val', val_folders)):
        infos = []
        for folder in folders:
            infos.extend(convert_b2d_clip(data_root, folder))
        path = osp.join(out_dir, f'b2d_infos_{split}.pkl')
        with open(path, 'wb') as f:
            pickle.dump(infos, f)
        written[split] = path
        if verbose:
            print(f'{split}: {len(infos)} frames of {len(folders)} clips -> '
                  f'{path}')
    return written
