"""Rule-based ego motions: control families, rollout, LiDAR-frame poses.

docs/method.md section 2. Ego frame: +x forward, +y left, yaw ``psi``
counter-clockwise from +x, origin at the rear axle on the ground. LiDAR frame:
+x right, +y forward; ``lidar2ego`` (4 x 4) maps LiDAR coordinates to ego
coordinates, so ego -> LiDAR uses its inverse.
"""
from typing import Sequence, Tuple

import numpy as np

__all__ = [
    'control_families', 'tile_controls', 'rollout_controls',
    'ego_poses_to_lidar'
]


def control_families(accels: Sequence[float],
                     yaw_rates: Sequence[float]) -> np.ndarray:
    """Every (acceleration, yaw rate) pair, yaw rate varying fastest.

    Args:
        accels (Sequence[float]): Longitudinal accelerations, m/s^2, (A,).
        yaw_rates (Sequence[float]): Yaw rates, rad/s, (Y,).

    Returns:
        np.ndarray: float64 (A * Y, 2) of ``(a, w)``.
    """
    a = np.asarray(accels, dtype=np.float64).reshape(-1)
    w = np.asarray(yaw_rates, dtype=np.float64).reshape(-1)
    if a.size == 0 or w.size == 0:
        raise ValueError('accels and yaw_rates need at least one value each, '
                         f'got {a.size} and {w.size}')
    aa, ww = np.meshgrid(a, w, indexing='ij')
    return np.stack([aa.reshape(-1), ww.reshape(-1)], axis=1)


def tile_controls(families: np.ndarray, num_slots: int) -> np.ndarray:
    """Slot ``s`` gets family ``s % F`` (every family before any repeats).

    Args:
        families (np.ndarray): (F, 2) ``(a, w)``.
        num_slots (int): S, >= 1.

    Returns:
        np.ndarray: float64 (S, 2).
    """
    if num_slots < 1:
        raise ValueError(f'num_slots must be >= 1, got {num_slots}')
    families = np.asarray(families, dtype=np.float64)
    return families[np.arange(num_slots) % families.shape[0]]


def rollout_controls(v0: float, accels: np.ndarray, yaw_rates: np.ndarray,
                     num_steps: int, dt: float) -> np.ndarray:
    """Roll constant controls out from the current speed (docs/method.md,
    section 2).

    ``v_t = max(0, v0 + a t dt)``, ``psi_t = w t dt``,
    ``x_t = sum_{j<=t} v_j cos(psi_j) dt``, ``y_t = sum_{j<=t} v_j sin(psi_j)
    dt`` for ``t = 1..T`` (explicit Euler with the end-of-step velocity).

    Args:
        v0 (float): Current ego speed, m/s, >= 0 (negative is clamped to 0).
        accels (np.ndarray): (S,) accelerations, m/s^2.
        yaw_rates (np.ndarray): (S,) yaw rates, rad/s.
        num_steps (int): T, >= 1.
        dt (float): Step, seconds, > 0.

    Returns:
        np.ndarray: float64 (S, T, 4) states ``(x, y, psi, v)``, ego frame
        at the current time, metres / rad / m/s.
    """
    if num_steps < 1 or not dt > 0:
        raise ValueError(f'need num_steps >= 1 and dt > 0, got {num_steps}, '
                         f'{dt}')
    a = np.asarray(accels, dtype=np.float64).reshape(-1, 1)
    w = np.asarray(yaw_rates, dtype=np.float64).reshape(-1, 1)
    if a.shape != w.shape:
        raise ValueError(f'accels {a.shape} and yaw_rates {w.shape} differ')
    t = np.arange(1, num_steps + 1, dtype=np.float64)[None, :] * dt  # (1, T)
    v = np.maximum(0.0, max(float(v0), 0.0) + a * t)  # (S, T)
    psi = w * t
    x = np.cumsum(v * np.cos(psi) * dt, axis=1)
    y = np.cumsum(v * np.sin(psi) * dt, axis=1)
    return np.stack([x, y, psi, v], axis=-1)


def ego_poses_to_lidar(states: np.ndarray,
                       lidar2ego: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Ego-frame poses to LiDAR/BEV-frame centres and headings.

    The pose position is taken on the ego ground plane (z = 0) and mapped by
    ``inv(lidar2ego)``; the heading is the LiDAR-frame yaw of the mapped unit
    direction ``(cos psi, sin psi, 0)``, so the small roll/pitch of the
    sensor mount is handled exactly.

    Args:
        states (np.ndarray): (..., 4) ``(x, y, psi, v)``, ego frame.
        lidar2ego (np.ndarray): (4, 4) homogeneous ego <- LiDAR transform.

    Returns:
        tuple[np.ndarray, np.ndarray]: centres (..., 2) LiDAR x, y, metres,
        and headings (...) rad, counter-clockwise from LiDAR +x, in
        ``(-pi, pi]``.
    """
    lidar2ego = np.asarray(lidar2ego, dtype=np.float64)
    if lidar2ego.shape != (4, 4):
        raise ValueError(f'lidar2ego must be (4, 4), got {lidar2ego.shape}')
    states = np.asarray(states, dtype=np.float64)
    ego2lidar = np.linalg.inv(lidar2ego)
    rot, trans = ego2lidar[:3, :3], ego2lidar[:3, 3]
    x, y, psi = states[..., 0], states[..., 1], states[..., 2]
    pos = np.stack([x, y, np.zeros_like(x)], axis=-1) @ rot.T + trans
    direction = np.stack(
        [np.cos(psi), np.sin(psi),
         np.zeros_like(psi)], axis=-1) @ rot.T
    headings = np.arctan2(direction[..., 1], direction[..., 0])
    return pos[..., :2], headings
