"""The demo's CAN bus expansion: per scene the files nuscenes-devkit's
``NuScenesCanBus`` reads (pose 50 Hz, ms_imu and steeranglefeedback 100 Hz,
vehicle_monitor 2 Hz with speeds in km/h, route, meta), 1 s beyond the
scene's first and last keyframe.

numpy and pyquaternion only.
"""
import os.path as osp

import numpy as np

from .json_io import dump_json, quat_wxyz, to_list
from .scene_layout import (WHEELBASE, SceneLayout, ego_motion, ego_pose,
                           road_point)

# Steering wheel angle / road wheel angle, for the CAN steering feedback.
STEER_RATIO = 15.0


def write_can_bus(root: str, scene_name: str, t0_us: int, t_end: float,
                  scene2global: np.ndarray, layout: SceneLayout) -> None:
    """Write ``<root>/<scene_name>_*.json`` as nuscenes-devkit's
    NuScenesCanBus reads them.

    Args:
        root (str): The ``can_bus`` folder.
        scene_name (str): e.g. ``scene-0061``.
        t0_us (int): Timestamp (us) of the scene's t = 0, its first
            keyframe.
        t_end (float): Time (s) of the scene's last keyframe; messages run
            from t = -1 s to t_end + 1 s.
        scene2global (np.ndarray): Scene-to-global (4, 4).
        layout (SceneLayout): The scene's road (curvature, ground).
    """

    def times(rate: float, offset: float = 0.0) -> np.ndarray:
        return np.round(
            np.arange(-1.0 + offset, t_end + 1.0 + 1e-9, 1.0 / rate), 6)

    def utime(t: float) -> int:
        return t0_us + int(round(t * 1e6))

    kappa = layout.curvature
    steer = -STEER_RATIO * np.arctan(
        WHEELBASE * kappa)  # rad, positive = right turn (devkit)
    msgs = {
        'pose': [],
        'ms_imu': [],
        'steeranglefeedback': [],
        'vehicle_monitor': []
    }
    for t in times(50.0):
        pose, (_, v, a) = scene2global @ ego_pose(t, layout), ego_motion(t)
        msgs['pose'].append(
            dict(
                accel=[a, v * v * kappa, 0.0],
                orientation=quat_wxyz(pose[:3, :3]),
                pos=to_list(pose[:3, 3]),
                rotation_rate=[0.0, 0.0, v * kappa],
                utime=utime(t),
                vel=[v, 0.0, 0.0]))
    for t in times(100.0):
        pose, (_, v, a) = scene2global @ ego_pose(t, layout), ego_motion(t)
        msgs['ms_imu'].append(
            dict(
                linear_accel=[a, v * v * kappa, 9.81],
                q=quat_wxyz(pose[:3, :3]),
                rotation_rate=[0.0, 0.0, v * kappa],
                utime=utime(t)))
        msgs['steeranglefeedback'].append(
            dict(utime=utime(t), value=float(steer)))
    for t in times(2.0, offset=0.013):
        _, v, _ = ego_motion(t)
        rpm = v / (2 * np.pi * 0.31) * 60.0  # 0.31 m wheel radius
        msgs['vehicle_monitor'].append(
            dict(
                available_distance=150,
                battery_level=80,
                brake=0,
                brake_switch=1,
                gear_position=7,
                left_signal=0,
                rear_left_rpm=round(rpm, 2),
                rear_right_rpm=round(rpm, 2),
                right_signal=0,
                steering=round(float(np.degrees(steer)), 1),
                steering_speed=0.0,
                throttle=200,
                utime=utime(t),
                vehicle_speed=round(v * 3.6, 2),
                yaw_rate=round(float(np.degrees(v * kappa)), 1)))
    meta = {}
    for name, rows in msgs.items():
        dump_json(osp.join(root, f'{scene_name}_{name}.json'), rows)
        span = (rows[-1]['utime'] - rows[0]['utime']) * 1e-6
        meta[name] = dict(
            message_count=len(rows),
            message_freq=(len(rows) - 1) / span,
            timespan=span)
    dump_json(osp.join(root, f'{scene_name}_meta.json'), meta)
    s_lo, s_hi = ego_motion(-1.0)[0] - 50.0, ego_motion(t_end + 1.0)[0] + 50.0
    x, y, _ = road_point(np.arange(s_lo, s_hi, 0.5), 0.0, layout)
    route = np.stack([x, y], 1) @ scene2global[:2, :2].T + scene2global[:2, 3]
    dump_json(osp.join(root, f'{scene_name}_route.json'), route.tolist())
