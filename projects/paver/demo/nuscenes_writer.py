"""Write PAVER's built-in demo: a small synthetic dataset of several scenes in
nuScenes layout (command line: ``tools/create_demo_data.py``).

:func:`generate_demo_scene` writes ``len(train_frames)`` training and
``len(val_frames)`` validation scenes, each of the given number of keyframes
at 2 Hz (default 2 x 4 and 2 x 3). The scenes are named after the official
``v1.0-mini`` split of nuscenes-devkit (``nuscenes.utils.splits``: training
scenes ``scene-0061``, ``scene-0553``, ..., validation scenes ``scene-0103``,
``scene-0916``) only so that the devkit converter
(:mod:`..dataset_converters.vad_nuscenes_converter`, split ``auto``) puts
them in disjoint train and val info files by scene: the places are
synthetic. Each scene has its own log (``paverdemo-2024-01-01-12-<i>-00``,
scene i starts i minutes after 12:00 UTC), map and layout
(:mod:`.scene_layout`): scene 0 is the original demo scene
(:data:`~.scene_layout.DEMO_LAYOUT`: a road curving gently to the left,
curvature 0.003 1/m, ground flat behind the start and rising ahead, slopes
1.5 %, 3 %, 5 % from 4, 8, 12 m along the scene x axis); every other scene
draws its own turn (left or right, curvature 0.002 to 0.01 1/m), ground
profile, global yaw and traffic from the seed
(:func:`~.scene_layout.generate_layout`). The ego motion is every scene's:
5 m/s at t = 0, accelerating at 2/3 m/s^2 to 8 m/s at t = 4.5 s, then
constant, along the road centre line, pitched with the ground. The ego
passes parked and moving annotated boxes; lamp posts and buildings (not
annotated) line the road. Every sensor is ray-cast against the scene's one
geometry:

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
and ``*.depth.png``, ``maps/<token>.png`` (drivable-area mask per scene, 0.1
m per pixel), ``can_bus/<scene name>_*.json`` (CAN bus expansion: pose,
ms_imu, steeranglefeedback, vehicle_monitor, route, meta; vehicle_monitor
speed in km/h) and ``demo_meta.json``, the ground truth tests compare
against: ``scenes`` (per scene its name, token, split, layout, ground planes
and scene-to-global transform), ``frames`` (every keyframe, training scenes
first, in table order, with its ``scene_index``, ``split`` and
``frame_idx``: ego poses, speeds, calibrations, the expected sensor2lidar of
every camera) and ``instances`` (boxes; an annotation's ``frame`` indexes
``frames``). The seed jitters object placement, sizes and colours and draws
the layouts of scenes 1, 2, ..., never the ego motion. The location is
written as ``boston-seaport`` (right-hand traffic) only so that tools that
check location names accept it.

numpy, OpenCV and pyquaternion only (no torch, no OpenMMLab).
"""
import hashlib
import json
import os
import os.path as osp
import shutil
import time
from typing import Dict, List, Sequence, Tuple

import cv2
import numpy as np
from pyquaternion import Quaternion

from ..dataset_converters.vad_nuscenes_converter import NUSCENES_TABLES
from ..structures.conventions import VAD_CAMERA_ORDER
from .camera_render import IMG_H, IMG_W, render_camera
from .can_bus_writer import STEER_RATIO, write_can_bus
from .lidar_raycast import (BEAM_ELEVATIONS_DEG, LIDAR_MAX_RANGE, NUM_COLUMNS,
                            lidar_sweep)
from .scene_layout import (ACCEL, DEMO_LAYOUT, SPEED0, SPEED1, WHEELBASE,
                           SceneLayout, agent_state, box_set, build_world,
                           ego_motion, ego_pose, generate_layout, make_pose,
                           mapped_area, road_coords, scene_to_global)

# The scene names of nuscenes-devkit's official v1.0-mini split
# (nuscenes.utils.splits.mini_train / mini_val), in its order: the converter
# splits the demo by them.
TRAIN_SCENE_NAMES = ('scene-0061', 'scene-0553', 'scene-0655', 'scene-0757',
                     'scene-0796', 'scene-1077', 'scene-1094', 'scene-1100')
VAL_SCENE_NAMES = ('scene-0103', 'scene-0916')
LOCATION = 'boston-seaport'
# Scene i is logged as LOGFILE_PATTERN.format(i) and starts at
# T0_US + i * SCENE_GAP_US (2024-01-01 12:00 UTC + i min); keyframes at 2 Hz.
LOGFILE_PATTERN = 'paverdemo-2024-01-01-12-{:02d}-00+0000'
T0_US, FRAME_DT_US, SCENE_GAP_US = 1704110400000000, 500000, 60000000
MAX_FRAMES = 40  # the traffic is laid out for up to 20 s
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


def scene_layouts(seed: int, num_scenes: int) -> List[SceneLayout]:
    """The layouts of the demo's scenes: scene 0 the original
    (``DEMO_LAYOUT``, a left turn), scene i > 0 drawn by ``generate_layout``
    from a generator seeded with ``(seed, i)``, turning right for odd i and
    left for even i (so that train and val both hold either turn)."""
    return [DEMO_LAYOUT] + [
        generate_layout(
            np.random.default_rng((seed, i)), -1.0 if i % 2 else 1.0)
        for i in range(1, num_scenes)
    ]


def _scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index``'s jitter: scene 0 keeps the demo's seed
    (its frames are the single-scene demo's), the others draw one."""
    if index == 0:
        return seed
    return int(np.random.default_rng((seed, index, 1)).integers(2**31))


def _write_map(path: str, scene2global: np.ndarray,
               layout: SceneLayout) -> None:
    """Drivable-area mask in the devkit's map convention (row 0 at the
    largest global y)."""
    hi = mapped_area(layout) @ scene2global[:2, :2].T + scene2global[:2,
                                                                     3] + 20.0
    width, height = (np.ceil(hi.max(0) / MAP_RES)).astype(int)
    gx, gy = np.meshgrid((np.arange(width) + 0.5) * MAP_RES,
                         (height - np.arange(height) - 0.5) * MAP_RES)
    inv = np.linalg.inv(scene2global)
    sx = inv[0, 0] * gx + inv[0, 1] * gy + inv[0, 3]
    sy = inv[1, 0] * gx + inv[1, 1] * gy + inv[1, 3]
    _, d = road_coords(sx, sy, layout)
    cv2.imwrite(path,
                np.where((d >= -4.25) & (d <= 5.25), 255, 0).astype(np.uint8))


def _tables_common(tok) -> Dict[str, list]:
    """Tables every scene shares: categories, attributes, visibility,
    sensors and their calibration (one vehicle)."""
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
    for channel, cs in sensor_calibration().items():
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
    return tb


def sensor_calibration() -> Dict[str, dict]:
    """Per channel the calibrated_sensor fields (translation, rotation,
    camera_intrinsic) of the demo's rig."""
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
    return calib


def _write_scene(out: str, tb: Dict[str, list], seed: int, index: int,
                 name: str, split: str, num_frames: int, layout: SceneLayout,
                 verbose: bool,
                 start: float) -> Tuple[dict, List[dict], List[dict]]:
    """Render scene ``index`` into ``out`` and append its rows to ``tb``.

    Returns the scene's ground truth, its frames and its instances (an
    annotation's ``frame`` is its index in the scene; the caller makes it
    global).
    """
    logfile = LOGFILE_PATTERN.format(index)
    t0_us = T0_US + index * SCENE_GAP_US
    world_seed = _scene_seed(seed, index)
    world, g_s = build_world(world_seed, layout), scene_to_global(layout)
    agents, statics = world['agents'], world['statics']
    # Scene 0 keeps the single-scene demo's tokens (and so its frames).
    prefix = ('paver-demo', str(seed)) + ((f'scene{index}', ) if index else ())

    def tok(*key) -> str:
        return hashlib.md5(
            '/'.join(prefix + tuple(map(str, key))).encode()).hexdigest()

    def shared_tok(*key) -> str:
        return hashlib.md5(
            '/'.join(('paver-demo', str(seed)) +
                     tuple(map(str, key))).encode()).hexdigest()

    log_tok, map_tok, scene_tok = tok('log'), tok('map'), tok('scene')
    tb['log'].append(
        dict(
            token=log_tok,
            logfile=logfile,
            vehicle='paver-demo',
            date_captured='2024-01-01',
            location=LOCATION))
    tb['map'].append(
        dict(
            token=map_tok,
            log_tokens=[log_tok],
            category='semantic_prior',
            filename=f'maps/{map_tok}.png'))
    _write_map(osp.join(out, 'maps', f'{map_tok}.png'), g_s, layout)
    calib = sensor_calibration()
    lidar2ego = calib_pose(*LIDAR_CALIB)
    rng = np.random.default_rng(seed + 1000 if index == 0 else (seed, index,
                                                                1000))
    frames, ann_rows = [], {i: [] for i in range(len(agents))}
    prev_sd = {ch: '' for ch in calib}
    visible_total = np.zeros((num_frames, len(agents)))
    area_total = np.zeros((num_frames, len(agents)))
    for k in range(num_frames):
        t, ts = k * FRAME_DT_US * 1e-6, t0_us + k * FRAME_DT_US
        _, speed, accel = ego_motion(t)
        e_scene = ego_pose(t, layout)
        ego2global = g_s @ e_scene
        sample_tok = tok('sample', k)
        frame = dict(
            sample_token=sample_tok,
            scene_index=index,
            scene_token=scene_tok,
            scene_name=name,
            split=split,
            frame_idx=k,
            timestamp=ts,
            t=t,
            speed=speed,
            accel=accel,
            yaw_rate=speed * layout.curvature,
            curvature=layout.curvature,
            ego2global_translation=_lst(ego2global[:3, 3]),
            ego2global_rotation=_quat(ego2global[:3, :3]),
            ego2global=_lst(ego2global),
            cams={})
        # LiDAR
        lidar_scene = e_scene @ lidar2ego
        points, kind = lidar_sweep(
            lidar_scene, box_set(agents, statics, t, lidar_scene, layout), rng,
            layout)
        lidar_name = f'samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{ts}.pcd.bin'
        points.tofile(osp.join(out, lidar_name))
        sensors = [('LIDAR_TOP', ts, ego2global, lidar_name, 'pcd', 0, 0)]
        frame.update(
            lidar_path=lidar_name,
            num_points=len(points),
            num_points_within_2m=int(
                (np.linalg.norm(points[:, :3], axis=1) < 2.0).sum()))
        num_lidar = np.bincount(kind[kind >= 0], minlength=len(agents))
        # Cameras
        for cam in VAD_CAMERA_ORDER:
            trans, quat, intr, offset = CAM_CALIB[cam]
            t_c, ts_c = t + offset * 1e-6, ts + offset
            e_c = ego_pose(t_c, layout)
            img, depth, visible, area = render_camera(
                e_c @ calib_pose(trans, quat), intr,
                box_set(agents, statics, t_c, layout=layout), len(agents),
                layout)
            visible_total[k] += visible
            area_total[k] += area
            img_name = f'samples/{cam}/{logfile}__{cam}__{ts_c}.jpg'
            cv2.imwrite(
                osp.join(out, img_name), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            depth_mm = np.where(depth * 1000.0 < 65535.5,
                                np.round(depth * 1000.0), 0)
            cv2.imwrite(
                osp.join(out, img_name[:-4] + DEPTH_SUFFIX),
                depth_mm.astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 3])
            cam2global = g_s @ e_c @ calib_pose(trans, quat)
            frame['cams'][cam] = dict(
                sample_data_token=tok('sd', cam, k),
                timestamp=ts_c,
                filename=img_name,
                depth_filename=img_name[:-4] + DEPTH_SUFFIX,
                ego2global_translation=_lst((g_s @ e_c)[:3, 3]),
                ego2global_rotation=_quat((g_s @ e_c)[:3, :3]),
                sensor2lidar=_lst(
                    np.linalg.inv(ego2global @ lidar2ego) @ cam2global))
            sensors.append(
                (cam, ts_c, g_s @ e_c, img_name, 'jpg', IMG_W, IMG_H))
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
                    calibrated_sensor_token=shared_tok('calib', channel),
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
            centre, yaw, vel = agent_state(agent, t, layout)
            if np.linalg.norm(centre[:2] - e_scene[:2, 3]) < ANNOTATION_RANGE:
                ann_rows[i].append(
                    dict(
                        frame=k,
                        centre=g_s[:3, :3] @ centre + g_s[:3, 3],
                        yaw=yaw + layout.scene_yaw,
                        vel=g_s[:3, :3] @ vel,
                        num_lidar_pts=int(num_lidar[i])))
        frames.append(frame)
        if verbose:
            print(
                f'{name} ({split}) frame {k + 1}/{num_frames}: '
                f'{len(points)} points, {time.time() - start:.1f} s',
                flush=True)
    instances = []
    for i, agent in enumerate(agents):
        rows = ann_rows[i]
        if not rows:
            continue
        # Annotate the whole span between the first and last in-range frame
        # (no gaps).
        k0, k1 = rows[0]['frame'], rows[-1]['frame']
        rows = [r for r in rows if k0 <= r['frame'] <= k1]
        inst_tok = tok('instance', i)
        ann_toks = [tok('ann', i, r['frame']) for r in rows]
        attr_toks = [shared_tok('attribute', agent['attribute'])
                     ] if agent['attribute'] else []
        inst = dict(
            token=inst_tok,
            scene_index=index,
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
                    frame_idx=k,
                    token=rec['token'],
                    translation=rec['translation'],
                    rotation=rec['rotation'],
                    velocity=_lst(r['vel']),
                    num_lidar_pts=r['num_lidar_pts'],
                    visibility=float(ratio)))
        tb['instance'].append(
            dict(
                token=inst_tok,
                category_token=shared_tok('category', agent['category']),
                nbr_annotations=len(rows),
                first_annotation_token=ann_toks[0],
                last_annotation_token=ann_toks[-1]))
        instances.append(inst)
    turn = 'left' if layout.curvature > 0 else 'right'
    tb['scene'].append(
        dict(
            token=scene_tok,
            log_token=log_tok,
            nbr_samples=num_frames,
            first_sample_token=tok('sample', 0),
            last_sample_token=tok('sample', num_frames - 1),
            name=name,
            description=(f'PAVER synthetic demo, seed {seed}, {split} scene '
                         f'{index}: ego accelerating on a road curving to '
                         f'the {turn} past parked and moving traffic')))
    write_can_bus(
        osp.join(out, 'can_bus'), name, t0_us,
        (num_frames - 1) * FRAME_DT_US * 1e-6, g_s, layout)
    ground_n, ground_c = layout.ground_planes()
    scene = dict(
        index=index,
        name=name,
        token=scene_tok,
        split=split,
        num_frames=num_frames,
        logfile=logfile,
        log_token=log_tok,
        map_token=map_tok,
        world_seed=world_seed,
        curvature=layout.curvature,
        scene_yaw=layout.scene_yaw,
        num_agents=len(agents),
        ground=dict(
            frame='scene',
            height='z = max_k(a_k * x + b_k)',
            planes=[[-n[0], -c]
                    for n, c in zip(ground_n.tolist(), ground_c.tolist())]),
        scene_to_global=_lst(g_s))
    return scene, frames, instances


def generate_demo_scene(out: str,
                        seed: int = 0,
                        train_frames: Sequence[int] = (4, 4),
                        val_frames: Sequence[int] = (3, 3),
                        version: str = 'v1.0-mini',
                        verbose: bool = True) -> dict:
    """Write the demo's scenes under ``out`` and return their ground truth.

    Args:
        out (str): Output nuScenes root; a previous demo there is replaced,
            any other non-empty folder is refused (FileExistsError).
        seed (int): Jitters object placement, sizes and colours and draws
            the layouts of scenes 1, 2, ...
        train_frames (Sequence[int]): Keyframes (2 Hz, 2..40) of each
            training scene, 1 to 8 scenes.
        val_frames (Sequence[int]): Keyframes of each validation scene, 1 to
            2 scenes (as many as v1.0-mini names).
        version (str): Name of the table folder.
        verbose (bool): Print progress.

    Returns:
        dict: The ground truth, also written to ``demo_meta.json``.
    """
    train_frames, val_frames = tuple(train_frames), tuple(val_frames)
    for what, counts, names in (('train_frames', train_frames,
                                 TRAIN_SCENE_NAMES), ('val_frames', val_frames,
                                                      VAL_SCENE_NAMES)):
        if not 1 <= len(counts) <= len(names):
            raise ValueError(
                f'{what}: between 1 and {len(names)} scenes (the v1.0-mini '
                f'split names {len(names)}), got {len(counts)}: {counts}')
        for n in counts:
            if not 2 <= n <= MAX_FRAMES:
                raise ValueError(
                    f'{what}: keyframes per scene must be in [2, '
                    f'{MAX_FRAMES}] (the traffic is laid out for up to 20 s), '
                    f'got {counts}')
    start = time.time()
    _prepare_out(out, version)
    plan = [(n, 'train', name)
            for n, name in zip(train_frames, TRAIN_SCENE_NAMES)]
    plan += [(n, 'val', name) for n, name in zip(val_frames, VAL_SCENE_NAMES)]
    layouts = scene_layouts(seed, len(plan))

    def shared_tok(*key) -> str:
        return hashlib.md5(
            '/'.join(('paver-demo', str(seed)) +
                     tuple(map(str, key))).encode()).hexdigest()

    tb = _tables_common(shared_tok)
    scenes, frames, instances = [], [], []
    for index, ((num_frames, split, name),
                layout) in enumerate(zip(plan, layouts)):
        scene, scene_frames, scene_instances = _write_scene(
            out, tb, seed, index, name, split, num_frames, layout, verbose,
            start)
        scene['first_frame'] = len(frames)
        for inst in scene_instances:
            for ann in inst['annotations']:
                ann['frame'] += len(frames)
        scenes.append(scene)
        frames += scene_frames
        instances += scene_instances
    for name, rows in tb.items():
        _dump(osp.join(out, version, f'{name}.json'), rows)
    calib = sensor_calibration()
    meta = dict(
        format='paver-demo/2',
        seed=seed,
        num_frames=len(frames),
        num_scenes=len(scenes),
        version=version,
        train_scenes=[s['name'] for s in scenes if s['split'] == 'train'],
        val_scenes=[s['name'] for s in scenes if s['split'] == 'val'],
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
            wheelbase=WHEELBASE,
            steer_ratio=STEER_RATIO,
            can_bus_speed_units=dict(pose_vel='m/s', vehicle_monitor='km/h')),
        calibration={
            ch: dict(
                cs,
                sensor2ego=_lst(calib_pose(cs['translation'], cs['rotation'])),
                time_offset_us=CAM_CALIB[ch][3] if ch in CAM_CALIB else 0)
            for ch, cs in calib.items()
        },
        scenes=scenes,
        frames=frames,
        instances=instances)
    _dump(osp.join(out, 'demo_meta.json'), meta)
    if verbose:
        print(f'demo: {len(scenes)} scenes ({sum(train_frames)} training, '
              f'{sum(val_frames)} validation keyframes) written to {out} in '
              f'{time.time() - start:.1f} s')
    return meta
