"""What the PAVER datasets share: the grid and image scale their pipeline
steps receive, the ego-speed settings, the end of loading and the
per-sample info the transforms read."""
import logging
import os.path as osp
from typing import Callable, List, Mapping, Optional, Sequence, Union

import mmengine
import numpy as np
from mmengine.dataset import BaseDataset
from mmengine.logging import print_log

from projects.paver.structures import BEVGrid
from projects.paver.structures.bev_grid import GridLike
from .ego_speed import speed_problem
from .samplers import split_epoch_index


def pad44(mat: Sequence[Sequence[float]]) -> np.ndarray:
    """A 3x3 or 4x4 matrix as a 4x4 float64 array."""
    mat = np.asarray(mat, dtype=np.float64)
    out = np.eye(4)
    out[:mat.shape[0], :mat.shape[1]] = mat
    return out


def camera_entry(img_path: str, cam2img: Sequence[Sequence[float]],
                 lidar2cam: np.ndarray) -> dict:
    """One camera of a sample: ``img_path``, ``cam2img`` (3x3),
    ``lidar2cam`` and ``lidar2img = pad44(cam2img) @ lidar2cam`` (4x4), as
    nested lists."""
    return dict(
        img_path=img_path,
        cam2img=np.asarray(cam2img, dtype=np.float64)[:3, :3].tolist(),
        lidar2cam=lidar2cam.tolist(),
        lidar2img=(pad44(cam2img) @ lidar2cam).tolist())


class PaverBaseDataset(BaseDataset):
    """Six cameras and a LiDAR sweep per sample, with the ego speed.

    A subclass reads its info format (:meth:`_parse_infos`) and links each
    sample to its neighbours for the pose speed (:meth:`_assign_speeds`);
    this class checks the info file, logs the samples whose speed fell back
    and turns a sample into the list-form keys the transforms read.

    The grid and the image scale are the model's: a pipeline step that
    leaves ``bev_grid`` or ``scale`` None (``LidarEvidenceTransform``,
    ``PaverActionTargets``, ``PaverMultiViewScalePad`` in the dataset
    ``_base_`` files) is given the dataset's ``bev_grid`` / ``img_scale``,
    which the experiment config takes from the model ``_base_``.

    Args:
        ann_file (str): Info file (relative to ``data_root`` unless
            absolute).
        data_root (str): Dataset root; relative paths resolve against it.
        pipeline (list): Data transforms (dicts or callables).
        bev_grid (BEVGrid | dict, optional): The grid of the steps that
            leave ``bev_grid`` None.
        img_scale (float, optional): The image scale of the steps that leave
            ``scale`` None.
        default_speed (float): Ego speed (m/s) when neither the vehicle's
            measurement nor neighbouring poses give one.
        max_speed (float): Largest plausible ego speed (m/s).
        max_pose_gap (float): Largest time gap (s) between two samples for
            their pose difference to count as a speed measurement.
        check_files (bool): Raise ``FileNotFoundError`` naming the file and
            the sample when a LiDAR or image file is missing.
        test_mode (bool): Evaluation mode.
        **kwargs: Passed to :class:`mmengine.dataset.BaseDataset`.

    Raises:
        ValueError: for an unusable ``default_speed``, or a step that leaves
            ``bev_grid`` / ``scale`` None when the dataset has none to give.
    """

    #: Values per point of the LiDAR file (``lidar_points.num_pts_feats``).
    NUM_PTS_FEATS = 5
    #: What one entry is called in messages.
    ENTRY = 'sample'

    def __init__(self,
                 ann_file: str,
                 data_root: str = '',
                 pipeline: Sequence[Union[dict, Callable]] = (),
                 bev_grid: Optional[GridLike] = None,
                 img_scale: Optional[float] = None,
                 default_speed: float = 5.0,
                 max_speed: float = 50.0,
                 max_pose_gap: float = 0.75,
                 check_files: bool = True,
                 test_mode: bool = False,
                 **kwargs) -> None:
        problem = speed_problem(default_speed, max_speed)
        if problem:
            raise ValueError(f'{type(self).__name__}: default_speed is '
                             f'{problem}')
        self.bev_grid = None if bev_grid is None else BEVGrid.build(bev_grid)
        self.img_scale = None if img_scale is None else float(img_scale)
        self.default_speed = float(default_speed)
        self.max_speed = float(max_speed)
        self.max_pose_gap = float(max_pose_gap)
        self.check_files = check_files
        super().__init__(
            ann_file=ann_file,
            data_root=data_root,
            pipeline=self._fill_pipeline(pipeline),
            test_mode=test_mode,
            **kwargs)

    def _fill_pipeline(
        self,
        pipeline: Sequence[Union[dict,
                                 Callable]]) -> List[Union[dict, Callable]]:
        """The steps with the dataset's grid and scale where they leave
        ``bev_grid`` / ``scale`` None (copies; callables as they are)."""
        given = dict(
            bev_grid=('bev_grid', self.bev_grid),
            scale=('img_scale', self.img_scale))
        steps = []
        for step in pipeline:
            if isinstance(step, Mapping):
                step = dict(step)
                for key, (name, value) in given.items():
                    if key in step and step[key] is None:
                        if value is None:
                            raise ValueError(
                                f'{type(self).__name__}: pipeline step '
                                f"{step.get('type')} leaves {key} None for "
                                f'the dataset to give, but the dataset has '
                                f'no {name}')
                        step[key] = value
            steps.append(step)
        return steps

    # ------------------------------------------------------------------ load
    def _parse_infos(self, annotations: object) -> List[dict]:
        """The loaded info file as sample dicts, each with ``token``,
        ``timestamp`` (s), ``lidar_path``, ``images``, ``lidar2ego``,
        ``ego2global`` and ``can_bus``."""
        raise NotImplementedError

    def _assign_speeds(self, samples: List[dict]) -> None:
        """Set ``ego_speed``, ``speed_source`` and ``speed_fallback`` of
        every sample (:func:`.ego_speed.assign_speed`)."""
        raise NotImplementedError

    def load_data_list(self) -> List[dict]:
        """Read the info file into sample dicts with their ego speeds."""
        if not osp.isfile(self.ann_file):
            raise FileNotFoundError(f'info file not found: {self.ann_file}')
        samples = self._parse_infos(mmengine.load(self.ann_file))
        if not samples:
            raise ValueError(f'{self.ann_file}: the info file lists no '
                             f'{self.ENTRY}s (an empty split?)')
        self._assign_speeds(samples)
        fallbacks = [s for s in samples if s['speed_fallback']]
        if fallbacks:
            print_log(
                f'{self.ann_file}: {len(fallbacks)} of {len(samples)} '
                f'{self.ENTRY}s skipped an unusable ego speed, e.g. '
                f"{self.ENTRY} {fallbacks[0]['token']}: "
                f"{fallbacks[0]['speed_fallback']}",
                logger='current',
                level=logging.WARNING)
        return samples

    # ------------------------------------------------------------------ get
    def get_data_info(self, idx: int) -> dict:
        """Sample ``idx`` with the list-form keys the transforms read
        (``lidar_points``, ``img_filename``, ``cam2img`` (4x4),
        ``lidar2cam``, ``lidar2img``, ``num_views``), and ``epoch`` (int):
        the training epoch when ``idx`` comes from :class:`PaverEpochSampler`
        (``epoch * len(self) + i``), else 0.

        Raises:
            FileNotFoundError: With ``check_files``, when the sweep or an image
                is missing; the message names the file and the sample.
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
                        f'{what} of {self.ENTRY} {info["token"]} not found: '
                        f'{path}')
        cams = list(info['images'].values())
        info['lidar_points'] = dict(
            lidar_path=info['lidar_path'], num_pts_feats=self.NUM_PTS_FEATS)
        info['img_filename'] = [c['img_path'] for c in cams]
        info['cam2img'] = [pad44(c['cam2img']) for c in cams]
        info['lidar2cam'] = [np.asarray(c['lidar2cam']) for c in cams]
        info['lidar2img'] = [np.asarray(c['lidar2img']) for c in cams]
        info['num_views'] = len(cams)
        return info
