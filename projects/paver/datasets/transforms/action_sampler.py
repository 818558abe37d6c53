"""Rule-based candidate ego motions for the PAVER targets (docs/method.md,
section 2)."""
import math
import numbers
import zlib
from typing import Optional, Sequence

import numpy as np
from mmcv.transforms import BaseTransform

from mmdet3d.registry import TRANSFORMS
from projects.paver.ops.action_rollout import (control_families,
                                               ego_poses_to_lidar,
                                               rollout_controls, tile_controls)

__all__ = ['ActionSampler']

_MASK32 = 0xFFFFFFFF


@TRANSFORMS.register_module()
class ActionSampler(BaseTransform):
    """Control families tiled over S slots, perturbed, rolled out T steps.

    The families are every pair of ``accels`` x ``yaw_rates``; slot ``s``
    takes family ``s % F``. In training each slot's acceleration and yaw rate
    get independent Gaussian noise; with ``test_mode=True`` there is none.
    Each slot is rolled out from the sample's ego speed with the equations of
    docs/method.md section 2
    (:func:`~projects.paver.ops.action_rollout.rollout_controls`) and
    mapped to the LiDAR/BEV frame through ``inv(lidar2ego)``.

    Defaults (ours): S = 12 (4 x 3 families, each once), T = 6 steps of
    0.5 s (VAD's 3 s planning horizon), accelerations (-2, -1, 0, 1) m/s^2
    (comfortable braking to mild speed-up), yaw rates (-0.15, 0, 0.15) rad/s
    (about 1.1 m/s^2 lateral at 7.5 m/s: lane change / gentle turn), noise
    0.3 m/s^2 and 0.04 rad/s (well under the set spacing, so families stay
    distinct). On the real nuScenes demo frame at 5 / 7.5 / 10 m/s the lateral
    queries of these rollouts cover 2.2 / 2.7 / 2.8 % of the 100 x 100 BEV
    cells in training (paper: 2.66 %), all in the forward half of the ego
    frame.

    Randomness, reproducible yet fresh, and the same after a resume: every
    sample draws its noise from its own ``numpy.random.Generator`` seeded by
    ``SeedSequence([seed, crc32(token), epoch])``, state that a checkpoint
    restores rather than state a worker process keeps:

    - ``epoch`` is ``results['epoch']``, which the PAVER datasets take from
      :class:`~projects.paver.datasets.samplers.PaverEpochSampler`'s
      indices (0 when absent, e.g. a tool calling the pipeline directly):
      each epoch draws new noise, and a run killed and resumed mid-epoch
      draws exactly what the uninterrupted run draws.
    - ``token`` makes samples independent of each other.
    - ``seed`` is the constructor argument (``tools/analysis/audit_targets.py
      --seed`` sets it).

    Nothing depends on the worker, the number of workers or the rank, so 1
    and N processes build the same targets, and mmengine's ``worker_init_fn``
    (which seeds numpy's global state alike every epoch) is never relied on.

    Speed rules: ``ego_speed`` must be a real number in ``[0, max_speed]``
    m/s (the datasets apply their fallbacks before this step); a missing or
    non-finite value uses ``default_speed`` when one is configured; anything
    else (a string, a negative or an implausible speed) raises naming the
    sample, never silently clamped.

    Required keys:
        - ego_speed (float): current speed, m/s (``default_speed`` if absent
          or non-finite and one is configured).
        - lidar2ego (np.ndarray): (4, 4) ego <- LiDAR; falls back to
          ``results['lidar_points']['lidar2ego']`` (mmdet3d info layout).
        - token (str): sample token (``sample_idx`` if absent); seeds the
          noise.
        - epoch (int, optional): training epoch; seeds the noise (0 if
          absent).

    Added keys:
        - action_states (np.ndarray): float32 (S, T, 4) ego frame ``(x, y,
          psi, v)``, m / m / rad / m/s.
        - action_centers (np.ndarray): float32 (S, T, 2) LiDAR frame x, y, m.
        - action_headings (np.ndarray): float32 (S, T) LiDAR-frame yaw, rad,
          counter-clockwise from LiDAR +x.
        - action_controls (np.ndarray): float32 (S, 2) the perturbed ``(a,
          w)`` of every slot, m/s^2 and rad/s.

    Args:
        num_slots (int): S.
        num_steps (int): T.
        dt (float): Step, seconds.
        accels (Sequence[float]): Acceleration set, m/s^2.
        yaw_rates (Sequence[float]): Yaw-rate set, rad/s.
        accel_noise (float): Std of the training noise on a, m/s^2.
        yaw_rate_noise (float): Std of the training noise on w, rad/s.
        seed (int): Base seed of the noise.
        test_mode (bool): No noise (evaluation).
        default_speed (float, optional): Speed used when ``ego_speed`` is
            missing or not finite; None raises instead.
        max_speed (float): Largest accepted ``ego_speed``, m/s (at 80 m/s
            every rollout leaves VAD's 30 m forward range in one step).
    """

    def __init__(self,
                 num_slots: int = 12,
                 num_steps: int = 6,
                 dt: float = 0.5,
                 accels: Sequence[float] = (-2.0, -1.0, 0.0, 1.0),
                 yaw_rates: Sequence[float] = (-0.15, 0.0, 0.15),
                 accel_noise: float = 0.3,
                 yaw_rate_noise: float = 0.04,
                 seed: int = 0,
                 test_mode: bool = False,
                 default_speed: Optional[float] = None,
                 max_speed: float = 50.0) -> None:
        if num_slots < 1 or num_steps < 1 or not dt > 0:
            raise ValueError('ActionSampler needs num_slots >= 1, num_steps '
                             f'>= 1, dt > 0; got {num_slots}, {num_steps}, '
                             f'{dt}')
        if accel_noise < 0 or yaw_rate_noise < 0:
            raise ValueError('noise scales must be >= 0, got '
                             f'{accel_noise}, {yaw_rate_noise}')
        self.num_slots = int(num_slots)
        self.num_steps = int(num_steps)
        self.dt = float(dt)
        self.accels = tuple(float(a) for a in accels)
        self.yaw_rates = tuple(float(w) for w in yaw_rates)
        self.accel_noise = float(accel_noise)
        self.yaw_rate_noise = float(yaw_rate_noise)
        self.seed = int(seed)
        self.test_mode = bool(test_mode)
        self.max_speed = float(max_speed)
        self.default_speed = (None if default_speed is None else
                              float(default_speed))
        if self.default_speed is not None and not (0 <= self.default_speed <=
                                                   self.max_speed):
            raise ValueError(f'default_speed must be in [0, {max_speed}] '
                             f'm/s, got {default_speed}')
        self._base_controls = tile_controls(
            control_families(self.accels, self.yaw_rates), self.num_slots)

    def sample_generator(self,
                         token: str,
                         epoch: int = 0) -> np.random.Generator:
        """The noise generator of one sample in one epoch (see class
        doc)."""
        if int(epoch) < 0:
            raise ValueError(f'epoch must be >= 0, got {epoch}')
        entropy = [
            self.seed & _MASK32, (self.seed >> 32) & _MASK32,
            zlib.crc32(token.encode('utf-8')),
            int(epoch)
        ]
        return np.random.default_rng(np.random.SeedSequence(entropy))

    def controls(self, token: str, epoch: int = 0) -> np.ndarray:
        """Per-slot ``(a, w)`` (S, 2) float64, perturbed unless test mode."""
        if self.test_mode:
            return self._base_controls.copy()
        rng = self.sample_generator(token, epoch)
        noise = rng.standard_normal((self.num_slots, 2))
        return self._base_controls + noise * np.array(
            [self.accel_noise, self.yaw_rate_noise])

    def _speed(self, results: dict) -> float:
        v0 = results.get('ego_speed')
        token = results.get('token', '?')
        if v0 is not None and (isinstance(v0, (bool, str, bytes))
                               or not isinstance(v0, numbers.Real)):
            raise TypeError(f'ActionSampler: sample {token}: ego_speed must '
                            f'be a real number (m/s), got {v0!r}')
        if v0 is None or not math.isfinite(float(v0)):
            if self.default_speed is None:
                raise KeyError('ActionSampler needs a finite '
                               f"results['ego_speed'] (m/s), got {v0!r} "
                               f'(sample {token}); set default_speed to fall '
                               'back')
            return self.default_speed
        v0 = float(v0)
        if not 0 <= v0 <= self.max_speed:
            raise ValueError(f'ActionSampler: sample {token}: ego_speed '
                             f'{v0:g} m/s is outside [0, {self.max_speed:g}]'
                             ' (the datasets fall back to another speed '
                             'source before this step)')
        return v0

    @staticmethod
    def _lidar2ego(results: dict) -> np.ndarray:
        mat = results.get('lidar2ego')
        if mat is None:
            mat = results.get('lidar_points', {}).get('lidar2ego')
        if mat is None:
            raise KeyError("ActionSampler needs results['lidar2ego'] (4x4 "
                           "ego <- LiDAR) or results['lidar_points']"
                           "['lidar2ego']")
        mat = np.asarray(mat, dtype=np.float64)
        if mat.shape != (4, 4) or not np.isfinite(mat).all():
            raise ValueError("results['lidar2ego'] must be a finite (4, 4) "
                             f'matrix, got shape {mat.shape}')
        return mat

    def transform(self, results: dict) -> dict:
        """Add ``action_states``, ``action_centers``, ``action_headings`` and
        ``action_controls``."""
        token = str(results.get('token', results.get('sample_idx', '')))
        controls = self.controls(token, int(results.get('epoch', 0)))
        states = rollout_controls(
            self._speed(results), controls[:, 0], controls[:, 1],
            self.num_steps, self.dt)
        centers, headings = ego_poses_to_lidar(states,
                                               self._lidar2ego(results))
        results['action_states'] = states.astype(np.float32)
        results['action_centers'] = centers.astype(np.float32)
        results['action_headings'] = headings.astype(np.float32)
        results['action_controls'] = controls.astype(np.float32)
        return results

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(num_slots={self.num_slots}, '
                f'num_steps={self.num_steps}, dt={self.dt}, '
                f'accels={self.accels}, yaw_rates={self.yaw_rates}, '
                f'accel_noise={self.accel_noise}, '
                f'yaw_rate_noise={self.yaw_rate_noise}, seed={self.seed}, '
                f'test_mode={self.test_mode}, '
                f'default_speed={self.default_speed}, '
                f'max_speed={self.max_speed})')
