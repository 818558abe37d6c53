"""Bench2Drive (CARLA) frames for PAVER pretraining, from Bench2DriveZoo's
``b2d_infos_*.pkl``."""
import logging
import os.path as osp
from typing import Callable, List, Sequence, Union

import mmengine
import numpy as np
from mmengine.dataset import BaseDataset
from mmengine.logging import print_log
from pyquaternion import Quaternion

from mmdet3d.registry import DATASETS
from projects.paver.structures import B2D_CAMERA_ORDER
from .ego_speed import assign_speed, speed_problem
from .paver_nuscenes_dataset import _pad44
from .samplers import split_epoch_index

SPEED_SOURCES = ('ego_vel', 'ego_pose', 'default')


@DATASETS.register_module()
class PaverB2DDataset(BaseDataset):
    """Bench2Drive frames with six cameras and the LiDAR sweep.

    Reads the info files of Bench2DriveZoo's ``mmcv/datasets/prepare_B2D.py``
    (or PAVER's ``tools/create_b2d_data.py``, which writes the same): a list
    of per-frame dicts in right-handed, nuScenes-style frames. The infos name
    no LiDAR file; the sweep is ``<data_root>/<folder>/lidar/<frame>.laz`` of
    the raw clip, which ``PaverLoadB2DPoints`` brings into the infos' LiDAR
    frame (docs/bench2drive.md).

    Keys of a sample (those of ``PaverNuScenesDataset``, plus ``folder`` and
    ``frame_idx``):

    - ``token`` (``'<folder>/<frame:05d>'``), ``scene_token`` (the clip
      folder), ``prev``/``next`` (tokens of the neighbouring frames of the
      clip in the info file, '' at its ends), ``timestamp`` (s,
      ``frame_idx / frame_rate``, as Bench2DriveZoo's VAD dataset).
    - ``lidar_path`` (str) and ``lidar_points = dict(lidar_path,
      num_pts_feats=3)``.
    - ``images``: ``CAM_* -> dict(img_path, cam2img 3x3, lidar2cam 4x4,
      lidar2img 4x4)`` in :data:`B2D_CAMERA_ORDER`, Bench2DriveZoo's order
      (the order its datasets iterate ``info['sensors']``), and the same as
      lists ``img_filename``, ``cam2img`` (4x4), ``lidar2cam``, ``lidar2img``.
      As Bench2DriveZoo builds them: ``lidar2cam = inv(cam2ego) @
      lidar2ego``, ``lidar2img = intrinsic_pad @ lidar2cam``; the image scale
      of a config is applied later by the pipeline.
    - ``lidar2ego`` (``sensors['LIDAR_TOP']['lidar2ego']``), ``ego2global``
      (``inv(world2ego)``), (4, 4) float64.
    - ``can_bus`` (18,) float64, Bench2DriveZoo's layout for the only frame
      of a single-frame queue: ``[0:3]`` position zeroed and ``[17]`` the
      yaw in degrees zeroed (its ``union2one`` zeroes both for a queue's
      first frame), ``[3:7]`` the quaternion (w, x, y, z) of ``ego_yaw``
      about z, ``[7:10]`` ``ego_vel``, ``[10:13]`` ``ego_accel``, ``[13:16]``
      ``ego_rotation_rate``, ``[16]`` ``ego_yaw`` in [0, 2 pi). A NaN yaw
      becomes pi/2 (Bench2DriveZoo's VAD dataset); other non-finite entries
      become 0, as Bench2Drive's docs advise for CARLA's None readings.
    - ``ego_speed`` (m/s), ``speed_source`` (``'ego_vel'``: the
      speedometer's ``ego_vel[0]``; ``'ego_pose'``; ``'default'``) and
      ``speed_fallback`` (why earlier sources were passed over).

    Ego speed rules (those of ``PaverNuScenesDataset``): a value that is not
    a real number (a string, a bool) raises ``TypeError`` naming the info
    file, the frame and the key; NaN or inf, negative (reversing) or above
    ``max_speed`` fall back to the ego-pose difference of neighbouring
    frames of the clip, then to ``default_speed``. ``None``, which CARLA's
    speedometer returns now and then (Bench2Drive's docs/anno.md), is a
    missing reading and falls back likewise.

    Args:
        ann_file (str): Info file (relative to ``data_root`` unless
            absolute).
        data_root (str): Bench2Drive root holding the clip folders named by
            ``folder`` (``data_path`` of the cameras is relative to it).
        pipeline (list): Data transforms.
        default_speed (float): Ego speed (m/s) when neither the speedometer
            nor neighbouring poses give one.
        max_speed (float): Largest plausible ego speed (m/s).
        max_pose_gap (float): Largest time gap (s) between two frames for
            their pose difference to count as a speed (frames without boxes
            are dropped from the infos, so neighbours can be apart).
        frame_rate (float): Frames per second of ``frame_idx``; Bench2Drive
            records at 10 Hz.
        check_files (bool): Raise ``FileNotFoundError`` naming the file and
            the frame when a sweep or an image is missing.
        test_mode (bool): Evaluation mode.
        **kwargs: Passed to :class:`mmengine.dataset.BaseDataset`.
    """

    METAINFO = dict(dataset='bench2drive', cameras=B2D_CAMERA_ORDER)

    def __init__(self,
                 ann_file: str,
                 data_root: str = '',
                 pipeline: Sequence[Union[dict, Callable]] = (),
                 default_speed: float = 5.0,
                 max_speed: float = 50.0,
                 max_pose_gap: float = 0.75,
                 frame_rate: float = 10.0,
                 check_files: bool = True,
                 test_mode: bool = False,
                 **kwargs) -> None:
        problem = speed_problem(default_speed, max_speed)
        if problem:
            raise ValueError(f'PaverB2DDataset: default_speed is {problem}')
        if not frame_rate > 0:
            raise ValueError(f'PaverB2DDataset: frame_rate must be > 0, got '
                             f'{frame_rate}')
        self.default_speed = float(default_speed)
        self.max_speed = float(max_speed)
        self.max_pose_gap = float(max_pose_gap)
        self.frame_rate = float(frame_rate)
        self.check_files = check_files
        super().__init__(
            ann_file=ann_file,
            data_root=data_root,
            pipeline=list(pipeline),
            test_mode=test_mode,
            **kwargs)

    # ------------------------------------------------------------------ load
    def load_data_list(self) -> List[dict]:
        """Read the info list into sample dicts."""
        if not osp.isfile(self.ann_file):
            raise FileNotFoundError(f'info file not found: {self.ann_file}')
        infos = mmengine.load(self.ann_file)
        if not isinstance(infos, (list, tuple)):
            raise ValueError(
                f'{self.ann_file}: expected a list of frame dicts as '
                "Bench2DriveZoo's prepare_B2D.py writes, got "
                f'{type(infos).__name__}')
        if not infos:
            raise ValueError(f'{self.ann_file}: the info file lists no '
                             'frames (an empty split?)')
        samples = [self._parse(info) for info in infos]
        self._assign_speeds(samples)
        fallbacks = [s for s in samples if s['speed_fallback']]
        if fallbacks:
            print_log(
                f'{self.ann_file}: {len(fallbacks)} of {len(samples)} '
                'frames skipped an unusable ego speed, e.g. frame '
                f"{fallbacks[0]['token']}: {fallbacks[0]['speed_fallback']}",
                logger='current',
                level=logging.WARNING)
        return samples

    def _matrix(self, value: object, token: str, key: str) -> np.ndarray:
        mat = np.asarray(value, dtype=np.float64)
        if mat.shape != (4, 4) or not np.all(np.isfinite(mat)):
            raise ValueError(f'{self.ann_file}: frame {token}: {key} must be '
                             f'a finite 4x4 matrix, got shape {mat.shape}')
        return mat

    def _parse(self, info: dict) -> dict:
        """One info entry -> sample dict."""
        token = f"{info.get('folder', '?')}/{info.get('frame_idx', '?')}"
        try:
            folder, frame_idx = str(info['folder']), int(info['frame_idx'])
            token = f'{folder}/{frame_idx:05d}'
            sensors = info['sensors']
            cams = [k for k in sensors if 'CAM' in k]
            if tuple(cams) != B2D_CAMERA_ORDER:
                raise ValueError(
                    f'{self.ann_file}: frame {token}: sensors list the '
                    f'cameras {cams}; Bench2DriveZoo feeds them in the '
                    f'order they are listed and PAVER in {B2D_CAMERA_ORDER}, '
                    'so they must agree')
            lidar2ego = self._matrix(sensors['LIDAR_TOP']['lidar2ego'], token,
                                     "sensors['LIDAR_TOP']['lidar2ego']")
            world2ego = self._matrix(info['world2ego'], token, 'world2ego')
            images = {}
            for cam in B2D_CAMERA_ORDER:
                cam2ego = self._matrix(sensors[cam]['cam2ego'], token,
                                       f"sensors['{cam}']['cam2ego']")
                intrinsic = np.asarray(sensors[cam]['intrinsic'], np.float64)
                if intrinsic.shape != (3, 3):
                    raise ValueError(
                        f'{self.ann_file}: frame {token}: sensors[{cam!r}]'
                        f"['intrinsic'] must be 3x3, got {intrinsic.shape}")
                lidar2cam = np.linalg.inv(cam2ego) @ lidar2ego
                images[cam] = dict(
                    img_path=osp.join(self.data_root,
                                      sensors[cam]['data_path']),
                    cam2img=intrinsic.tolist(),
                    lidar2cam=lidar2cam.tolist(),
                    lidar2img=(_pad44(intrinsic) @ lidar2cam).tolist())
            ego_vel = info['ego_vel']
            speed = ego_vel[0] if len(ego_vel) else None
            if isinstance(speed, np.ndarray) and speed.shape == ():
                speed = speed.item()
            if speed is not None:
                try:
                    speed_problem(speed, self.max_speed)
                except TypeError as err:
                    raise TypeError(f'{self.ann_file}: frame {token}: '
                                    f'ego_vel[0]: {err}') from None
            can_bus = self._single_frame_can_bus(info)
        except KeyError as err:
            raise KeyError(f'{self.ann_file}: Bench2Drive info of frame '
                           f'{token} has no key {err}') from None
        return dict(
            token=token,
            scene_token=folder,
            folder=folder,
            frame_idx=frame_idx,
            timestamp=frame_idx / self.frame_rate,
            lidar_path=osp.join(self.data_root, folder, 'lidar',
                                f'{frame_idx:05d}.laz'),
            lidar2ego=lidar2ego,
            ego2global=np.linalg.inv(world2ego),
            images=images,
            can_bus=can_bus,
            _speed=speed)

    @staticmethod
    def _single_frame_can_bus(info: dict) -> np.ndarray:
        """Bench2DriveZoo's can_bus for the only frame of a queue."""
        yaw = float(np.nan_to_num(float(info['ego_yaw']), nan=np.pi / 2))
        can_bus = np.zeros(18)
        can_bus[3:7] = Quaternion(axis=[0, 0, 1], radians=yaw).elements
        for sl, key in ((slice(7, 10), 'ego_vel'), (slice(10,
                                                          13), 'ego_accel'),
                        (slice(13, 16), 'ego_rotation_rate')):
            values = np.array([np.nan if v is None else v for v in info[key]],
                              np.float64)
            can_bus[sl] = np.where(np.isfinite(values), values, 0.0)
        can_bus[16] = yaw % (2 * np.pi)
        return can_bus

    def _assign_speeds(self, samples: List[dict]) -> None:
        """Ego speed per frame: speedometer, else neighbouring poses, else
        the default; also links ``prev``/``next`` within each clip."""
        order = sorted(
            range(len(samples)),
            key=lambda i: (samples[i]['folder'], samples[i]['frame_idx']))
        for rank, idx in enumerate(order):
            sample = samples[idx]
            neighbours = [
                samples[order[j]] for j in (rank - 1, rank + 1)
                if 0 <= j < len(order)
                and samples[order[j]]['folder'] == sample['folder']
            ]
            sample['prev'] = next(
                (n['token']
                 for n in neighbours if n['frame_idx'] < sample['frame_idx']),
                '')
            sample['next'] = next(
                (n['token']
                 for n in neighbours if n['frame_idx'] > sample['frame_idx']),
                '')
            speed = sample.pop('_speed')
            missing = ('ego_vel missing (None: the speedometer returned '
                       'nothing)', ) if speed is None else ()
            measured = None if speed is None else ('ego_vel', 'ego_vel[0]',
                                                   speed)
            assign_speed(sample, measured, neighbours, self.max_pose_gap,
                         self.default_speed, self.max_speed, missing)

    # ------------------------------------------------------------------ get
    def get_data_info(self, idx: int) -> dict:
        """Frame ``idx`` with the list-form keys the transforms read, and
        ``epoch`` (int): the training epoch when ``idx`` comes from
        :class:`PaverEpochSampler` (``epoch * len(self) + i``), else 0.

        Raises:
            FileNotFoundError: With ``check_files``, when the sweep or an
                image is missing; the message names the file and the frame.
        """
        # PaverEpochSampler encodes the epoch in the index.
        epoch, idx = split_epoch_index(idx, len(self))
        info = super().get_data_info(idx)
        info['epoch'] = epoch
        if self.check_files:
            paths = [('LiDAR sweep', info['lidar_path'])
                     ] + [(f'{cam} image', cam_info['img_path'])
                          for cam, cam_info in info['images'].items()]
            for what, path in paths:
                if not osp.isfile(path):
                    raise FileNotFoundError(
                        f'{what} of frame {info["token"]} not found: {path}')
        cams = list(info['images'].values())
        info['lidar_points'] = dict(
            lidar_path=info['lidar_path'], num_pts_feats=3)
        info['img_filename'] = [c['img_path'] for c in cams]
        info['cam2img'] = [_pad44(c['cam2img']) for c in cams]
        info['lidar2cam'] = [np.asarray(c['lidar2cam']) for c in cams]
        info['lidar2img'] = [np.asarray(c['lidar2img']) for c in cams]
        info['num_views'] = len(cams)
        return info
