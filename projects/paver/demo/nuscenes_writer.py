"""Write PAVER's built-in demo scene: a small synthetic dataset in nuScenes
layout (command line: ``tools/create_demo_data.py``).

:func:`generate_demo_scene` writes one scene (``scene-9000``) of
``num_frames`` keyframes at 2 Hz. The ego drives along a road curving gently
to the left (curvature 0.003 1/m) at a known speed: 5 m/s at t = 0,
accelerating at 2/3 m/s^2 to 8 m/s at t = 4.5 s, then constant. The ground is
flat behind the start and rises ahead (slopes 1.5 %, 3 %, 5 % from 4, 8, 12 m
along the scene x axis); the ego pose pitches with it. The ego passes parked
and moving annotated boxes; lamp posts and buildings (not annotated) line the
road. Every sensor is ray-cast against this one geometry
(:mod:`.scene_layout`):

- ``LIDAR_TOP`` (:mod:`.lidar_raycast`): 32 beams (-30.67 to +10.67 deg, ring
  0 lowest) x 1084 columns = 34,688 points per sweep, float32 (x, y, z,
  intensity, ring), LiDAR frame (+x right, +y forward), nuScenes' real
  lidar2ego. Rays hitting the ego's own body give roof returns; rays without
  a return within 70 m are written as near-zero points (range < 0.5 m,
  intensity 0), as real sweeps hold them. The sweep is instantaneous at the
  sample timestamp (no motion distortion).
- six 1600 x 900 cameras (:mod:`.camera_render`) with the real calibration of
  the frame in ``../shared/data/nuscenes_demo`` (intrinsics, cam2ego and
  trigger offsets to the LiDAR, so each camera has its own ego pose as in
  nuScenes), and beside each image its metric depth map ``<image
  name>.depth.png``: uint16, millimetres of camera-frame z (along the optical
  axis), 0 where nothing lies within 65.535 m. The cameras do not see the ego
  body.

Layout under ``out``: ``<version>/*.json`` (the 13 tables nuscenes-devkit's
``NuScenes`` loads), ``samples/LIDAR_TOP/*.pcd.bin``, ``samples/CAM_*/*.jpg``
and ``*.depth.png``, ``maps/<token>.png`` (drivable-area mask, 0.1 m per
pixel), ``can_bus/scene-9000_*.json`` (CAN bus expansion: pose, ms_imu,
steeranglefeedback, vehicle_monitor, route, meta; vehicle_monitor speed in
km/h) and ``demo_meta.json``, the ground truth tests compare against (ego
poses, speeds, calibrations, the expected sensor2lidar of every camera,
boxes). The seed jitters object placement, sizes and colours, never the ego
motion. The location is written as ``boston-seaport`` (right-hand traffic)
only so that tools that check location names accept it: the place is
synthetic.

numpy, OpenCV and pyquaternion only (no torch, no OpenMMLab).
"""
import hashlib
import json
import os
import os.path as osp
import shutil
import time
from typing import Dict, List, Sequence

import cv2
import numpy as np
from pyquaternion import Quaternion

from ..dataset_converters.vad_nuscenes_converter import NUSCENES_TABLES
from ..structures.conventions import VAD_CAMERA_ORDER
from .camera_render import IMG_H, IMG_W, render_camera
from .lidar_raycast import (BEAM_ELEVATIONS_DEG, LIDAR_MAX_RANGE, NUM_COLUMNS,
                            lidar_sweep)
from .scene_layout import (ACCEL, GROUND_C, GROUND_N, KAPPA, SCENE_YAW, SPEED0,
                           SPEED1, WHEELBASE, agent_state, box_set,
                           build_world, ego_motion, ego_pose, make_pose,
                           road_point, scene_to_global)

SCENE_NAME, LOCATION = 'scene-9000', 'boston-seaport'
LOGFILE = 'paverdemo-2024-01-01-12-00-00+0000'
# 2024-01-01 12:00 UTC; keyframes at 2 Hz.
T0_US, FRAME_DT_US = 1704110400000000, 500000
DEPTH_SUFFIX = '.depth.png'
# Real nuScenes calibration (n015-2018-07-24-11-22-45+0800): translation (m,
# ego frame), rotation (w, x, y, z), intrinsics (f, cx, cy) in px, trigger time
# relative to the LiDAR (us).
LIDAR_CALIB = ((0.943713, 0.0, 1.84023), (0.70779551, -0.00649224, 0.01064621,
                                          -0.70630731))
CAM_CALIB = {
    'CAM_FRONT': ((1.700791, 0.015946, 1.510958), (-0.49980154, 0.50303162,
                                                   -0.49977981, 0.49737084),
                  (1266.4172, 816.267, 491.5071), -35491),
    'CAM_FRONT_RIGHT': ((1.550848, -0.493405, 1.495748),
                        (0.20603479, -0.20269405, 0.68245078, -0.67136109),
                        (1260.8474, 807.9682, 495.3344), -27612),
    'CAM_FRONT_LEFT': ((1.523878, 0.494631, 1.509328),
                       (0.6757265, -0.67362665, 0.21214015,
                        -0.21122827), (1272.5979, 826.6155, 479.7517), -43107),
    'CAM_BACK': ((0.028326, 0.003451, 1.579103), (0.50378727, -0.4974025,
                                                  -0.49418502, 0.50454961),
                 (809.221, 829.2196, 481.7784), -10426),
    'CAM_BACK_LEFT': ((1.035691, 0.484795, 1.59097), (-0.69241856, 0.70316194,
                                                      0.11648343, -0.11203318),
                      (1256.7415, 792.1126, 492.7757), -528),
    'CAM_BACK_RIGHT': ((1.014878, -0.480568, 1.562395),
                       (-0.1228098, 0.13240084, 0.70043058,
                        -0.69049603), (1259.5137, 807.2529, 501.1958), -20058),
}
# Steering wheel angle / road wheel angle, for the CAN steering feedback.
STEER_RATIO = 15.0
MAP_RES = 0.1  # m per map pixel (nuscenes-devkit's default map_resolution)
ANNOTATION_RANGE = 60.0  # m from the ego within which an agent is annotated
# nuScenes-lidarseg names and indices (VAD's converter reads 'index').
CATEGORIES = ('noise', 'animal', 'human.pedestrian.adult',
              'human.pedestrian.child', 'human.pedestrian.construction_worker',
              'human.pedestrian.personal_mobility',
              'human.pedestrian.police_officer', 'human.pedestrian.stroller',
              'human.pedestrian.wheelchair', 'movable_object.barrier',
              'movable_object.debris', 'movable_object.pushable_pullable',
              'movable_object.trafficcone', 'static_object.bicycle_rack',
              'vehicle.bicycle', 'vehicle.bus.bendy', 'vehicle.bus.rigid',
              'vehicle.car', 'vehicle.construction',
              'vehicle.emergency.ambulance', 'vehicle.emergency.police',
              'vehicle.motorcycle', 'vehicle.trailer', 'vehicle.truck',
              'flat.driveable_surface', 'flat.other', 'flat.sidewalk',
              'flat.terrain', 'static.manmade', 'static.other',
              'static.vegetation', 'vehicle.ego')
ATTRIBUTES = ('vehicle.moving', 'vehicle.stopped', 'vehicle.parked',
              'cycle.with_rider', 'cycle.without_rider',
              'pedestrian.sitting_lying_down', 'pedestrian.standing',
              'pedestrian.moving')
VISIBILITY = (('1', 'v0-40'), ('2', 'v40-60'), ('3', 'v60-80'), ('4',
                                                                 'v80-100'))


def calib_pose(translation: Sequence[float],
               rotation: Sequence[float]) -> np.ndarray:
    """4x4 sensor-to-ego transform from a (translation, wxyz quaternion)
    calibration."""
    return make_pose(Quaternion(rotation).rotation_matrix, translation)


# ------------------------------------------------------------------ writing
def _lst(a: np.ndarray) -> list:
    """Plain nested float list (JSON)."""
    return np.asarray(a, np.float64).tolist()


def _quat(rot: np.ndarray) -> List[float]:
    """w, x, y, z quaternion of a (3, 3) rotation."""
    return list(Quaternion(matrix=rot, atol=1e-9).normalised.elements)


def _dump(path: str, obj: object) -> None:
    with open(path, 'w') as f:
        json.dump(obj, f, indent=1)


def _prepare_out(out: str, version: str) -> None:
    """Create ``out``; a previous demo there is replaced, any other content
    is refused."""
    if osp.isdir(out) and os.listdir(out):
        if not osp.isfile(osp.join(out, 'demo_meta.json')):
            raise FileExistsError(
                f'--out {out} exists, is not empty and holds no '
                'demo_meta.json: '
                'refusing to write the demo into it')
        with open(osp.join(out, 'demo_meta.json')) as f:
            old_version = json.load(f).get('version', version)
        for sub in {version, old_version, 'samples', 'maps', 'can_bus'}:
            shutil.rmtree(osp.join(out, sub), ignore_errors=True)
    for sub in [version, 'maps', 'can_bus'] + [
            f'samples/{c}' for c in ('LIDAR_TOP', ) + VAD_CAMERA_ORDER
    ]:
        os.makedirs(osp.join(out, sub), exist_ok=True)


def _write_map(path: str, scene2global: np.ndarray) -> None:
    """Drivable-area mask in the devkit's map convention (row 0 at the
    largest global y)."""
    s, d = np.meshgrid(np.linspace(-60, 160, 23),
                       (-15.0, 15.0))  # as scene_to_global
    x, y, _ = road_point(s, d)
    hi = np.stack([x.ravel(), y.ravel()],
                  1) @ scene2global[:2, :2].T + scene2global[:2, 3] + 20.0
    width, height = (np.ceil(hi.max(0) / MAP_RES)).astype(int)
    gx, gy = np.meshgrid((np.arange(width) + 0.5) * MAP_RES,
                         (height - np.arange(height) - 0.5) * MAP_RES)
    inv = np.linalg.inv(scene2global)
    sx = inv[0, 0] * gx + inv[0, 1] * gy + inv[0, 3]
    sy = inv[1, 0] * gx + inv[1, 1] * gy + inv[1, 3]
    d = 1.0 / KAPPA - np.hypot(sx, sy - 1.0 / KAPPA)
    cv2.imwrite(path,
                np.where((d >= -4.25) & (d <= 5.25), 255, 0).astype(np.uint8))


def _write_can_bus(root: str, scene2global: np.ndarray,
                   num_frames: int) -> None:
    """CAN bus expansion files as nuscenes-devkit's NuScenesCanBus reads
    them (1 s margins)."""
    t_end = (num_frames - 1) * FRAME_DT_US * 1e-6

    def times(rate: float, offset: float = 0.0) -> np.ndarray:
        return np.round(
            np.arange(-1.0 + offset, t_end + 1.0 + 1e-9, 1.0 / rate), 6)

    def utime(t: float) -> int:
        return T0_US + int(round(t * 1e6))

    steer = -STEER_RATIO * np.arctan(
        WHEELBASE * KAPPA)  # rad, positive = right turn (devkit)
    msgs = {
        'pose': [],
        'ms_imu': [],
        'steeranglefeedback': [],
        'vehicle_monitor': []
    }
    for t in times(50.0):
        pose, (_, v, a) = scene2global @ ego_pose(t), ego_motion(t)
        msgs['pose'].append(
            dict(
                accel=[a, v * v * KAPPA, 0.0],
                orientation=_quat(pose[:3, :3]),
                pos=_lst(pose[:3, 3]),
                rotation_rate=[0.0, 0.0, v * KAPPA],
                utime=utime(t),
                vel=[v, 0.0, 0.0]))
    for t in times(100.0):
        pose, (_, v, a) = scene2global @ ego_pose(t), ego_motion(t)
        msgs['ms_imu'].append(
            dict(
                linear_accel=[a, v * v * KAPPA, 9.81],
                q=_quat(pose[:3, :3]),
                rotation_rate=[0.0, 0.0, v * KAPPA],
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
                yaw_rate=round(float(np.degrees(v * KAPPA)), 1)))
    meta = {}
    for name, rows in msgs.items():
        _dump(osp.join(root, f'{SCENE_NAME}_{name}.json'), rows)
        span = (rows[-1]['utime'] - rows[0]['utime']) * 1e-6
        meta[name] = dict(
            message_count=len(rows),
            message_freq=(len(rows) - 1) / span,
            timespan=span)
    _dump(osp.join(root, f'{SCENE_NAME}_meta.json'), meta)
    s_lo, s_hi = ego_motion(-1.0)[0] - 50.0, ego_motion(t_end + 1.0)[0] + 50.0
    x, y, _ = road_point(np.arange(s_lo, s_hi, 0.5), 0.0)
    route = np.stack([x, y], 1) @ scene2global[:2, :2].T + scene2global[:2, 3]
    _dump(osp.join(root, f'{SCENE_NAME}_route.json'), route.tolist())


def generate_demo_scene(out: str,
                        seed: int = 0,
                        num_frames: int = 10,
                        version: str = 'v1.0-mini',
                        verbose: bool = True) -> dict:
    """Write the demo scene under ``out`` and return its ground truth.

    Args:
        out (str): Output nuScenes root; a previous demo there is replaced,
            any other non-empty folder is refused (FileExistsError).
        seed (int): Jitters object placement, sizes and colours.
        num_frames (int): Keyframes at 2 Hz, 2..40.
        version (str): Name of the table folder.
        verbose (bool): Print progress.

    Returns:
        dict: The ground truth, also written to ``demo_meta.json``.
    """
    if not 2 <= num_frames <= 40:
        raise ValueError(
            f'--num-frames must be in [2, 40] (the traffic is laid out for up '
            'to '
            f'20 s), got {num_frames}')
    start = time.time()
    _prepare_out(out, version)
    world, g_s = build_world(seed), scene_to_global()
    agents = world['agents']

    def tok(*key) -> str:
        return hashlib.md5(
            '/'.join(('paver-demo', str(seed)) +
                     tuple(map(str, key))).encode()).hexdigest()

    tb: Dict[str, list] = {name: [] for name in NUSCENES_TABLES}
    tb['category'] = [
        dict(
            token=tok('category', n),
            name=n,
            description=f'{n} (nuScenes)',
            index=i) for i, n in enumerate(CATEGORIES)
    ]
    tb['attribute'] = [
        dict(token=tok('attribute', n), name=n, description=n)
        for n in ATTRIBUTES
    ]
    tb['visibility'] = [
        dict(
            token=t,
            level=lvl,
            description=f'visibility of whole object is '
            f'between {lvl[1:].replace("-", " and ")} %')
        for t, lvl in VISIBILITY
    ]
    log_tok, map_tok, scene_tok = tok('log'), tok('map'), tok('scene')
    tb['log'] = [
        dict(
            token=log_tok,
            logfile=LOGFILE,
            vehicle='paver-demo',
            date_captured='2024-01-01',
            location=LOCATION)
    ]
    tb['map'] = [
        dict(
            token=map_tok,
            log_tokens=[log_tok],
            category='semantic_prior',
            filename=f'maps/{map_tok}.png')
    ]
    _write_map(osp.join(out, 'maps', f'{map_tok}.png'), g_s)
    calib = {
        'LIDAR_TOP':
        dict(
            translation=list(LIDAR_CALIB[0]),
            rotation=list(LIDAR_CALIB[1]),
            camera_intrinsic=[])
    }
    for cam, (trans, quat, (f, cx, cy), _) in CAM_CALIB.items():
        calib[cam] = dict(
            translation=list(trans),
            rotation=list(quat),
            camera_intrinsic=[[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    for channel, cs in calib.items():
        tb['sensor'].append(
            dict(
                token=tok('sensor', channel),
                channel=channel,
                modality='lidar' if channel == 'LIDAR_TOP' else 'camera'))
        tb['calibrated_sensor'].append(
            dict(
                token=tok('calib', channel),
                sensor_token=tok('sensor', channel),
                **cs))
    lidar2ego = calib_pose(*LIDAR_CALIB)
    rng = np.random.default_rng(seed + 1000)
    frames, ann_rows = [], {i: [] for i in range(len(agents))}
    prev_sd = {ch: '' for ch in calib}
    visible_total = np.zeros((num_frames, len(agents)))
    area_total = np.zeros((num_frames, len(agents)))
    for k in range(num_frames):
        t, ts = k * FRAME_DT_US * 1e-6, T0_US + k * FRAME_DT_US
        _, speed, accel = ego_motion(t)
        e_scene = ego_pose(t)
        ego2global = g_s @ e_scene
        sample_tok = tok('sample', k)
        frame = dict(
            sample_token=sample_tok,
            timestamp=ts,
            t=t,
            speed=speed,
            accel=accel,
            yaw_rate=speed * KAPPA,
            curvature=KAPPA,
            ego2global_translation=_lst(ego2global[:3, 3]),
            ego2global_rotation=_quat(ego2global[:3, :3]),
            ego2global=_lst(ego2global),
            cams={})
        # LiDAR
        lidar_scene = e_scene @ lidar2ego
        points, kind = lidar_sweep(
            lidar_scene, box_set(agents, world['statics'], t, lidar_scene),
            rng)
        name = f'samples/LIDAR_TOP/{LOGFILE}__LIDAR_TOP__{ts}.pcd.bin'
        points.tofile(osp.join(out, name))
        sensors = [('LIDAR_TOP', ts, ego2global, name, 'pcd', 0, 0)]
        frame.update(
            lidar_path=name,
            num_points=len(points),
            num_points_within_2m=int(
                (np.linalg.norm(points[:, :3], axis=1) < 2.0).sum()))
        num_lidar = np.bincount(kind[kind >= 0], minlength=len(agents))
        # Cameras
        for cam in VAD_CAMERA_ORDER:
            trans, quat, intr, offset = CAM_CALIB[cam]
            t_c, ts_c = t + offset * 1e-6, ts + offset
            e_c = ego_pose(t_c)
            img, depth, visible, area = render_camera(
                e_c @ calib_pose(trans, quat), intr,
                box_set(agents, world['statics'], t_c), len(agents))
            visible_total[k] += visible
            area_total[k] += area
            name = f'samples/{cam}/{LOGFILE}__{cam}__{ts_c}.jpg'
            cv2.imwrite(
                osp.join(out, name), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            depth_mm = np.where(depth * 1000.0 < 65535.5,
                                np.round(depth * 1000.0), 0)
            cv2.imwrite(
                osp.join(out, name[:-4] + DEPTH_SUFFIX),
                depth_mm.astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 3])
            cam2global = g_s @ e_c @ calib_pose(trans, quat)
            frame['cams'][cam] = dict(
                sample_data_token=tok('sd', cam, k),
                timestamp=ts_c,
                filename=name,
                depth_filename=name[:-4] + DEPTH_SUFFIX,
                ego2global_translation=_lst((g_s @ e_c)[:3, 3]),
                ego2global_rotation=_quat((g_s @ e_c)[:3, :3]),
                sensor2lidar=_lst(
                    np.linalg.inv(ego2global @ lidar2ego) @ cam2global))
            sensors.append((cam, ts_c, g_s @ e_c, name, 'jpg', IMG_W, IMG_H))
        for channel, ts_s, pose, filename, fmt, width, height in sensors:
            ep_tok, sd_tok = tok('ego_pose', channel, k), tok('sd', channel, k)
            tb['ego_pose'].append(
                dict(
                    token=ep_tok,
                    timestamp=ts_s,
                    rotation=_quat(pose[:3, :3]),
                    translation=_lst(pose[:3, 3])))
            tb['sample_data'].append(
                dict(
                    token=sd_tok,
                    sample_token=sample_tok,
                    ego_pose_token=ep_tok,
                    calibrated_sensor_token=tok('calib', channel),
                    timestamp=ts_s,
                    fileformat=fmt,
                    is_key_frame=True,
                    height=height,
                    width=width,
                    filename=filename,
                    prev=prev_sd[channel],
                    next=tok('sd', channel, k +
                             1) if k + 1 < num_frames else ''))
            prev_sd[channel] = sd_tok
        tb['sample'].append(
            dict(
                token=sample_tok,
                timestamp=ts,
                scene_token=scene_tok,
                prev=tok('sample', k - 1) if k else '',
                next=tok('sample', k + 1) if k + 1 < num_frames else ''))
        for i, agent in enumerate(agents):
            centre, yaw, vel = agent_state(agent, t)
            if np.linalg.norm(centre[:2] - e_scene[:2, 3]) < ANNOTATION_RANGE:
                ann_rows[i].append(
                    dict(
                        frame=k,
                        centre=g_s[:3, :3] @ centre + g_s[:3, 3],
                        yaw=yaw + SCENE_YAW,
                        vel=g_s[:3, :3] @ vel,
                        num_lidar_pts=int(num_lidar[i])))
        frames.append(frame)
        if verbose:
            print(
                f'frame {k + 1}/{num_frames}: {len(points)} points, '
                f'{time.time() - start:.1f} s',
                flush=True)
    instances = []
    for i, agent in enumerate(agents):
        rows = ann_rows[i]
        if not rows:
            continue
        # Annotate the whole span between the first and last in-range frame (no
        # gaps).
        k0, k1 = rows[0]['frame'], rows[-1]['frame']
        rows = [r for r in rows if k0 <= r['frame'] <= k1]
        inst_tok = tok('instance', i)
        ann_toks = [tok('ann', i, r['frame']) for r in rows]
        attr_toks = [tok('attribute', agent['attribute'])
                     ] if agent['attribute'] else []
        inst = dict(
            token=inst_tok,
            category=agent['category'],
            attribute=agent['attribute'],
            size=agent['size'],
            speed_along_road=agent['speed'],
            colour_bgr=agent['colour'],
            annotations=[])
        for j, r in enumerate(rows):
            k = r['frame']
            ratio = visible_total[k, i] / area_total[k, i] if area_total[
                k, i] else 0.0
            vis = str(
                int(np.searchsorted([0.4, 0.6, 0.8], ratio, side='right') + 1))
            rec = dict(
                token=ann_toks[j],
                sample_token=tok('sample', k),
                instance_token=inst_tok,
                visibility_token=vis,
                attribute_tokens=attr_toks,
                translation=_lst(r['centre']),
                size=list(agent['size']),
                rotation=list(
                    Quaternion(axis=(0, 0, 1), angle=r['yaw']).elements),
                prev=ann_toks[j - 1] if j else '',
                next=ann_toks[j + 1] if j + 1 < len(rows) else '',
                num_lidar_pts=r['num_lidar_pts'],
                num_radar_pts=0)
            tb['sample_annotation'].append(rec)
            inst['annotations'].append(
                dict(
                    frame=k,
                    token=rec['token'],
                    translation=rec['translation'],
                    rotation=rec['rotation'],
                    velocity=_lst(r['vel']),
                    num_lidar_pts=r['num_lidar_pts'],
                    visibility=float(ratio)))
        tb['instance'].append(
            dict(
                token=inst_tok,
                category_token=tok('category', agent['category']),
                nbr_annotations=len(rows),
                first_annotation_token=ann_toks[0],
                last_annotation_token=ann_toks[-1]))
        instances.append(inst)
    tb['scene'] = [
        dict(
            token=scene_tok,
            log_token=log_tok,
            nbr_samples=num_frames,
            first_sample_token=tok('sample', 0),
            last_sample_token=tok('sample', num_frames - 1),
            name=SCENE_NAME,
            description=(f'PAVER synthetic demo, seed {seed}: ego '
                         'accelerating on a curved road past parked and '
                         'moving traffic'))
    ]
    for name, rows in tb.items():
        _dump(osp.join(out, version, f'{name}.json'), rows)
    _write_can_bus(osp.join(out, 'can_bus'), g_s, num_frames)
    meta = dict(
        format='paver-demo/1',
        seed=seed,
        num_frames=num_frames,
        version=version,
        scene_name=SCENE_NAME,
        scene_token=scene_tok,
        location=LOCATION,
        depth_maps=dict(
            suffix=DEPTH_SUFFIX,
            dtype='uint16',
            unit='mm',
            invalid=0,
            max_m=65.535,
            quantity='camera-frame z along the optical axis'),
        lidar=dict(
            num_beams=len(BEAM_ELEVATIONS_DEG),
            num_columns=NUM_COLUMNS,
            elevations_deg=_lst(BEAM_ELEVATIONS_DEG),
            max_range_m=LIDAR_MAX_RANGE,
            columns=['x', 'y', 'z', 'intensity', 'ring'],
            frame='LiDAR: +x right, +y forward, +z up',
            no_return='near-zero points (range < 0.5 m), intensity 0'),
        ego_motion=dict(
            speed0=SPEED0,
            accel=ACCEL,
            speed1=SPEED1,
            curvature=KAPPA,
            wheelbase=WHEELBASE,
            steer_ratio=STEER_RATIO,
            can_bus_speed_units=dict(pose_vel='m/s', vehicle_monitor='km/h')),
        ground=dict(
            frame='scene',
            height='z = max_k(a_k * x + b_k)',
            planes=[[-n[0], -c]
                    for n, c in zip(GROUND_N.tolist(), GROUND_C.tolist())]),
        scene_to_global=_lst(g_s),
        calibration={
            ch: dict(
                cs,
                sensor2ego=_lst(calib_pose(cs['translation'], cs['rotation'])),
                time_offset_us=CAM_CALIB[ch][3] if ch in CAM_CALIB else 0)
            for ch, cs in calib.items()
        },
        frames=frames,
        instances=instances)
    _dump(osp.join(out, 'demo_meta.json'), meta)
    if verbose:
        print(f'demo scene written to {out} in {time.time() - start:.1f} s')
    return meta
