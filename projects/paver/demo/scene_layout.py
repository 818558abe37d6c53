"""Geometry, ray casting and rendering of PAVER's synthetic demo scene.

Used by ``tools/create_demo_data.py`` (which writes the nuScenes tables and files). Frames: the
*scene* frame has the road start at the origin heading +x, z up; the ego frame is nuScenes' (+x
forward, +y left, origin on the ground under the rear axle); the LiDAR frame +x right, +y forward.
The road is a circle arc of curvature ``KAPPA`` (left turn); the ground is the maximum of a few
planes (flat, then rising); every sensor ray is cast exactly against the ground and oriented boxes.
"""
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

IMG_W, IMG_H = 1600, 900

BEAM_ELEVATIONS_DEG = np.linspace(-30.67, 10.67, 32)  # HDL-32E; ring 0 is the lowest beam
NUM_COLUMNS, AZIMUTH_START_DEG, LIDAR_MAX_RANGE = 1084, -98.0, 70.0
# Ego body in the LiDAR frame as (centre, size): roof and sensor mount 0.25 m below the sensor,
# lower body of the 4.084 x 1.85 m Renault Zoe. They give the roof returns real sweeps have (about
# a quarter of the points within 2 m of the sensor).
EGO_BODY = (((0.0, -0.175, -0.6), (1.1, 1.15, 0.7)), ((0.0, 0.40, -1.22), (1.85, 4.08, 0.56)))
SPEED0, ACCEL, SPEED1 = 5.0, 2.0 / 3.0, 8.0  # m/s, m/s^2, m/s
KAPPA, WHEELBASE = 0.003, 2.588  # road curvature (1/m, to the left), ego wheelbase (m)
GROUND_KINKS = ((4.0, 0.015), (8.0, 0.03), (12.0, 0.05))  # (scene x in m, slope from there on)
SCENE_YAW = 0.35  # global frame = scene frame rotated by this yaw (rad), then shifted
ASPHALT, MARKING, SIDEWALK, GRASS = 0, 1, 2, 3
MATERIAL_BGR = np.array([(70, 72, 75), (225, 228, 230), (150, 158, 165), (70, 125, 80)], np.float32)
MATERIAL_REFL = np.array([9.0, 85.0, 25.0, 14.0])  # LiDAR intensity at normal incidence
SKY_HORIZON = np.array((235, 220, 205), np.float32)  # BGR
SKY_ZENITH = np.array((200, 140, 85), np.float32)
# Annotated agents: category, attribute, arc length s0 (m) at t = 0, lateral offset d (m, left
# positive, ego lane centre 0), speed along the road (m/s), faces against the road, size (w, l, h).
AGENTS = (
    ('vehicle.car', 'vehicle.moving', 18.0, 0.0, 7.5, False, (1.85, 4.5, 1.55)),  # lead car
    ('vehicle.car', 'vehicle.moving', -12.0, 0.0, 6.0, False, (1.8, 4.3, 1.5)),  # follower
    ('vehicle.car', 'vehicle.moving', 62.0, 3.5, -9.0, True, (1.9, 4.7, 1.6)),  # oncoming
    ('vehicle.car', 'vehicle.moving', -30.0, 3.5, -8.0, True, (1.85, 4.4, 1.5)),
    ('vehicle.bus.rigid', 'vehicle.moving', 105.0, 3.5, -8.0, True, (2.9, 11.5, 3.4)),
    ('vehicle.car', 'vehicle.parked', -8.0, -3.0, 0.0, False, (1.8, 4.4, 1.5)),
    ('vehicle.car', 'vehicle.parked', 11.0, -3.0, 0.0, False, (1.85, 4.6, 1.6)),
    ('vehicle.car', 'vehicle.parked', 19.0, -3.0, 0.0, True, (1.8, 4.3, 1.5)),
    ('vehicle.car', 'vehicle.parked', 33.0, -3.0, 0.0, False, (1.9, 4.8, 1.7)),
    ('vehicle.car', 'vehicle.parked', 41.0, -3.0, 0.0, False, (1.8, 4.2, 1.5)),
    ('vehicle.truck', 'vehicle.parked', 55.0, -3.1, 0.0, False, (2.5, 7.5, 3.2)),
    ('human.pedestrian.adult', 'pedestrian.moving', 24.0, -6.0, 1.3, False, (0.65, 0.7, 1.75)),
    ('human.pedestrian.adult', 'pedestrian.standing', 40.0, -7.0, 0.0, True, (0.6, 0.6, 1.7)),
    ('human.pedestrian.adult', 'pedestrian.moving', 16.0, 6.8, -1.2, True, (0.6, 0.7, 1.8)),
    ('movable_object.trafficcone', None, 70.0, -2.1, 0.0, False, (0.4, 0.4, 0.75)),
    ('movable_object.trafficcone', None, 73.0, -2.1, 0.0, False, (0.4, 0.4, 0.75)),
    ('movable_object.barrier', None, 77.0, -2.6, 0.0, False, (0.5, 2.2, 1.0)),
)
# Kind codes of a ray hit besides agent indices (>= 0).
HIT_GROUND, HIT_NONE, HIT_EGO, HIT_STATIC = -1, -2, -3, -4


# ----------------------------------------------------------------------------- geometry
def _ground_planes() -> Tuple[np.ndarray, np.ndarray]:
    """Ground z = max_k(a_k x + b_k), scene frame, as half-spaces n_k . p + c_k >= 0 (K, 3), (K,).

    A maximum of planes is convex, so a ray from above leaves the free space at the first plane it
    crosses: exact, vectorised ray casting without iteration.
    """
    planes, a_prev, b_prev = [(0.0, 0.0)], 0.0, 0.0
    for x_k, a_k in GROUND_KINKS:
        h_k = a_prev * x_k + b_prev
        a_prev, b_prev = a_k, h_k - a_k * x_k
        planes.append((a_prev, b_prev))
    ab = np.array(planes)
    return np.stack([-ab[:, 0], np.zeros(len(ab)), np.ones(len(ab))], 1), -ab[:, 1]


GROUND_N, GROUND_C = _ground_planes()


def ground_height(x: np.ndarray) -> np.ndarray:
    """Ground height (m) at scene x (m), any shape."""
    x = np.asarray(x, np.float64)
    return np.max(-GROUND_N[:, 0] * x[..., None] - GROUND_C, axis=-1)


def ground_slope(x: float) -> float:
    """dz/dx of the ground at scene x."""
    return float(-GROUND_N[np.argmax(-GROUND_N[:, 0] * x - GROUND_C), 0])


def road_point(s: ArrayLike, d: ArrayLike) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scene x, y (m) and heading (rad) at arc length s and lateral offset d (m, left positive)
    of the road; any broadcastable shapes."""
    radius, phi = 1.0 / KAPPA, np.asarray(s, np.float64) * KAPPA
    return (radius - d) * np.sin(phi), radius - (radius - d) * np.cos(phi), phi


def road_coords(x: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Arc length s and lateral offset d (m) of scene points (the road is a circle arc)."""
    radius = 1.0 / KAPPA
    return radius * np.arctan2(x, radius - y), radius - np.hypot(x, y - radius)


def ground_material(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Material id of the ground at scene (x, y): lanes 3.5 m, parking strip, sidewalks, grass."""
    s, d = road_coords(x, y)
    mat = np.full(d.shape, GRASS, np.int64)
    mat[(d >= -7.5) & (d <= 8.5)] = SIDEWALK
    mat[(d >= -4.25) & (d <= 5.25)] = ASPHALT
    line = (np.abs(d + 1.75) < 0.075) | (np.abs(d - 5.25) < 0.075)
    line |= (np.abs(d - 1.75) < 0.075) & (np.mod(s, 8.0) < 3.0)  # dashed 3 m on, 5 m off
    mat[line] = MARKING
    return mat


def rot_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw`` (rad) about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_pose(rotation: np.ndarray, translation: ArrayLike) -> np.ndarray:
    """(4, 4) rigid transform from a (3, 3) rotation and a (3,) translation."""
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, translation
    return pose


def ego_motion(t: float) -> Tuple[float, float, float]:
    """Arc length (m), speed (m/s) and acceleration (m/s^2) of the ego at time t (s)."""
    t1 = (SPEED1 - SPEED0) / ACCEL
    if t <= t1:
        return SPEED0 * t + 0.5 * ACCEL * t * t, SPEED0 + ACCEL * t, ACCEL
    return SPEED0 * t1 + 0.5 * ACCEL * t1 * t1 + SPEED1 * (t - t1), SPEED1, 0.0


def ego_pose(t: float) -> np.ndarray:
    """Ego-to-scene (4, 4) at time t (s): rear axle on the ground, on the road centre line,
    heading along the road and pitched so that both axles touch the ground."""
    s, _, _ = ego_motion(t)
    x, y, phi = road_point(s, 0.0)
    xf, _, _ = road_point(s + WHEELBASE, 0.0)
    z, zf = float(ground_height(x)), float(ground_height(xf))
    pitch = -np.arctan2(zf - z, WHEELBASE)  # nose up is a negative rotation about +y
    c, s_ = np.cos(pitch), np.sin(pitch)
    rot_y = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    return make_pose(rot_z(float(phi)) @ rot_y, (float(x), float(y), z))


def scene_to_global() -> np.ndarray:
    """Scene-to-global 4x4 that puts the mapped area at positive global coordinates."""
    s, d = np.meshgrid(np.linspace(-60, 160, 23), (-15.0, 15.0))
    x, y, _ = road_point(s, d)
    xy = np.stack([x.ravel(), y.ravel()], 1) @ rot_z(SCENE_YAW)[:2, :2].T
    return make_pose(rot_z(SCENE_YAW), (20.0 - xy[:, 0].min(), 20.0 - xy[:, 1].min(), 0.0))


def _jitter_colour(rng: np.random.Generator, base: Sequence[int]) -> List[int]:
    return [int(np.clip(c + rng.integers(-12, 13), 0, 255)) for c in base]


def build_world(seed: int) -> Dict[str, list]:
    """Agents (annotated, maybe moving) and static boxes (buildings, lamp posts) for a seed."""
    rng = np.random.default_rng(seed)
    car_palette = ((40, 40, 180), (180, 90, 30), (200, 200, 200), (35, 35, 35), (60, 150, 220),
                   (230, 230, 235), (60, 110, 60))
    fixed = {'vehicle.bus.rigid': (40, 170, 230), 'vehicle.truck': (205, 200, 195),
             'human.pedestrian.adult': (110, 60, 150), 'movable_object.trafficcone': (0, 110, 255),
             'movable_object.barrier': (40, 200, 230)}
    agents = []
    for cat, attr, s0, d, speed, reverse, size in AGENTS:
        moving = speed != 0.0
        s0 = s0 + rng.uniform(-1.0, 1.0) if moving else s0 + rng.uniform(-0.8, 0.8)
        d = d if moving else d + rng.uniform(-0.15, 0.15)  # moving agents keep their lane
        size = [float(v) for v in np.asarray(size) * rng.uniform(0.95, 1.05, 3)]
        base = fixed.get(cat, car_palette[int(rng.integers(len(car_palette)))])
        refl = {'vehicle': 45.0, 'human': 22.0}.get(cat.split('.')[0], 140.0)
        agents.append(dict(category=cat, attribute=attr, s0=float(s0), d=float(d), speed=speed,
                           reverse=reverse, size=size, colour=_jitter_colour(rng, base),
                           refl=refl * rng.uniform(0.8, 1.2)))
    statics = []
    facades = ((150, 160, 175), (120, 130, 150), (170, 170, 160), (110, 120, 125), (140, 150, 190))
    for side in (-1.0, 1.0):
        s = -100.0 + rng.uniform(0.0, 5.0)
        while s < 230.0:
            length, depth, height = rng.uniform(10, 25), rng.uniform(8, 14), rng.uniform(5, 16)
            x, y, phi = road_point(s + length / 2, side * (10.5 + depth / 2))
            base = float(ground_height(x)) - 4.0  # reach below the sloped ground
            statics.append(dict(centre=(float(x), float(y), base + (height + 4.0) / 2),
                                yaw=float(phi), lwh=(length, depth, height + 4.0), refl=30.0,
                                colour=_jitter_colour(rng, facades[int(rng.integers(5))])))
            s += length + rng.uniform(3.0, 8.0)
    for s in np.arange(-80.0, 220.0, 25.0):
        for d in (-4.8, 5.8):
            x, y, phi = road_point(s, d)
            statics.append(dict(centre=(float(x), float(y), float(ground_height(x)) + 3.0),
                                yaw=float(phi), lwh=(0.25, 0.25, 6.0), refl=60.0,
                                colour=[90, 90, 95]))
    return dict(agents=agents, statics=statics)


def agent_state(agent: dict, t: float) -> Tuple[np.ndarray, float, np.ndarray]:
    """Scene centre (3,), yaw (rad) and velocity (3,) of an agent at time t (s)."""
    x, y, phi = road_point(agent['s0'] + agent['speed'] * t, agent['d'])
    phi = float(phi)
    centre = np.array([x, y, ground_height(x) + agent['size'][2] / 2])
    speed = agent['speed'] * (1.0 - agent['d'] * KAPPA)  # ds/dt at lateral offset d
    vel = np.array([speed * np.cos(phi), speed * np.sin(phi), 0.0])
    vel[2] = ground_slope(float(x)) * vel[0]
    return centre, phi + (np.pi if agent['reverse'] else 0.0), vel


def box_set(agents: Sequence[dict], statics: Sequence[dict], t: float,
            lidar_pose: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Oriented boxes at time t: centres (M, 3), rotations (M, 3, 3), half sizes (M, 3) along the
    box axes (x = length), kinds (M,) (agent index or HIT_*), reflectivity (M,), colour (M, 3).
    With ``lidar_pose`` (LiDAR-to-scene) the ego body boxes are added (for the LiDAR only)."""
    cen, rot, half, kind, refl, colour = [], [], [], [], [], []
    for i, agent in enumerate(agents):
        c, yaw, _ = agent_state(agent, t)
        w, l, h = agent['size']
        cen.append(c), rot.append(rot_z(yaw)), half.append((l / 2, w / 2, h / 2))
        kind.append(i), refl.append(agent['refl']), colour.append(agent['colour'])
    for st in statics:
        cen.append(st['centre']), rot.append(rot_z(st['yaw'])), half.append(np.array(st['lwh']) / 2)
        kind.append(HIT_STATIC), refl.append(st['refl']), colour.append(st['colour'])
    if lidar_pose is not None:
        for c, size in EGO_BODY:
            cen.append(lidar_pose[:3, :3] @ c + lidar_pose[:3, 3]), rot.append(lidar_pose[:3, :3])
            half.append(np.array(size) / 2), kind.append(HIT_EGO), refl.append(5.0)
            colour.append((0, 0, 0))
    return dict(centre=np.array(cen, np.float64), rot=np.array(rot),
                half=np.array(half, np.float64), kind=np.array(kind), refl=np.array(refl),
                colour=np.array(colour, np.float32))


# ----------------------------------------------------------------------------- LiDAR
def _cast_boxes(origin: np.ndarray, dirs: np.ndarray, boxes: dict,
                chunk: int = 8192) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slab test of rays from one origin (3,) along unit ``dirs`` (N, 3) against oriented boxes.

    Returns the distance to the nearest entry (N,) (inf: no box), its box index (N,) and the
    outward normal (N, 3) of the face hit, all in the frame of ``origin``.
    """
    n = len(dirs)
    t_best, box_best, normal = np.full(n, np.inf), np.full(n, -1), np.zeros((n, 3))
    if len(boxes['kind']) == 0:
        return t_best, box_best, normal
    o_loc = np.einsum('mji,mj->mi', boxes['rot'], origin - boxes['centre'])  # (M, 3)
    num = len(o_loc)
    rot_cols = boxes['rot'].transpose(1, 0, 2).reshape(3, num * 3)  # d_loc via one matmul
    for start in range(0, n, chunk):
        d_loc = (dirs[start:start + chunk] @ rot_cols).reshape(-1, num, 3)  # (n, M, 3)
        with np.errstate(divide='ignore', invalid='ignore'):
            inv = 1.0 / d_loc
            t1, t2 = (-boxes['half'] - o_loc) * inv, (boxes['half'] - o_loc) * inv
        near = np.minimum(t1, t2)
        t_min, t_max = near.max(-1), np.maximum(t1, t2).min(-1)
        t_hit = np.where((t_max >= t_min) & (t_min > 1e-6), t_min, np.inf)
        m = np.argmin(t_hit, 1)
        rows = np.arange(len(m))
        t_best[start:start + chunk], box_best[start:start + chunk] = t_hit[rows, m], m
        axis = np.argmax(near[rows, m], 1)
        sign = -np.sign(d_loc[rows, m, axis])
        normal[start:start + chunk] = boxes['rot'][m, :, axis] * sign[:, None]
    return t_best, box_best, normal


def lidar_sweep(lidar_pose: np.ndarray, boxes: dict,
                rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray]:
    """Ray-cast one instantaneous 32-beam sweep.

    Args:
        lidar_pose (np.ndarray): LiDAR-to-scene transform, shape (4, 4).
        boxes (dict): ``box_set`` at the sweep time, with the ego body.
        rng (np.random.Generator): Range noise (1 cm), intensity noise, no-return points.

    Returns:
        tuple: Points (34688, 5) float32, LiDAR frame: x, y, z (m), intensity (0-255), ring
        (0 lowest beam), ordered column by column; hit kind per point (34688,) int (agent index,
        or HIT_GROUND / HIT_NONE / HIT_EGO / HIT_STATIC).
    """
    az = np.radians(AZIMUTH_START_DEG + np.arange(NUM_COLUMNS) * 360.0 / NUM_COLUMNS)
    az, el = np.meshgrid(az, np.radians(BEAM_ELEVATIONS_DEG), indexing='ij')  # column-major
    az, el = az.ravel(), el.ravel()
    dirs_l = np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], 1)
    rot, origin = lidar_pose[:3, :3], lidar_pose[:3, 3]
    dirs = dirs_l @ rot.T
    # Cull boxes that cannot be reached within the range.
    reach = np.linalg.norm(boxes['centre'] - origin, axis=1) - np.linalg.norm(boxes['half'], axis=1)
    near = {k: v[reach < LIDAR_MAX_RANGE] for k, v in boxes.items()}
    t_box, idx, n_box = _cast_boxes(origin, dirs, near)
    rate = dirs @ GROUND_N.T  # (N, K)
    with np.errstate(divide='ignore'):
        t_pl = np.where(rate < -1e-12, -(GROUND_N @ origin + GROUND_C) / rate, np.inf)
    k = np.argmin(t_pl, 1)
    t_gr = t_pl[np.arange(len(k)), k]
    use_box = t_box < t_gr
    t = np.where(use_box, t_box, t_gr)
    kind = np.where(use_box, near['kind'][np.maximum(idx, 0)], HIT_GROUND)
    n_gr = GROUND_N[k] / np.linalg.norm(GROUND_N[k], axis=1, keepdims=True)
    normal = np.where(use_box[:, None], n_box, n_gr)
    hit_pts = origin + t[:, None] * dirs
    refl = np.where(use_box, near['refl'][np.maximum(idx, 0)], 0.0)
    ground = ~use_box & np.isfinite(t)
    refl[ground] = MATERIAL_REFL[ground_material(hit_pts[ground, 0], hit_pts[ground, 1])]
    miss = ~np.isfinite(t) | (t > LIDAR_MAX_RANGE)
    kind[miss] = HIT_NONE
    cos_inc = np.abs(np.sum(normal * dirs, 1))
    intensity = np.round(refl * (0.3 + 0.7 * cos_inc) + rng.uniform(0, 2, len(t)))
    rng_noise = np.clip(rng.normal(0.0, 0.01, len(t)), -0.03, 0.03)
    pts = dirs_l * np.where(miss, 1.0, t + rng_noise)[:, None]
    # Rays without a return: near-zero points below the sensor, as in real nuScenes sweeps.
    r0 = rng.uniform(0.1, 0.45, int(miss.sum()))
    flat = np.stack([np.sin(az[miss]), np.cos(az[miss]), -0.4 * np.ones(len(r0))], 1)
    pts[miss] = flat / np.linalg.norm(flat, axis=1, keepdims=True) * r0[:, None]
    intensity[miss] = 0.0
    ring = np.tile(np.arange(len(BEAM_ELEVATIONS_DEG)), NUM_COLUMNS)
    out = np.concatenate([pts, np.clip(intensity, 0, 255)[:, None], ring[:, None]], 1)
    return out.astype(np.float32), kind


# ----------------------------------------------------------------------------- cameras
_FACES = [(a, sg) for a in range(3) for sg in (1.0, -1.0)]


def _face_quad(axis: int, sign: float) -> np.ndarray:
    b, c = (axis + 1) % 3, (axis + 2) % 3
    quad = np.zeros((4, 3))
    quad[:, axis] = sign
    quad[:, b], quad[:, c] = (-1, 1, 1, -1), (-1, -1, 1, 1)
    return quad


_FACE_QUADS = [_face_quad(a, sg) for a, sg in _FACES]


def _clip_near(poly: np.ndarray, near: float = 0.05) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (P, 3) to z >= near."""
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        if a[2] >= near:
            out.append(a)
        if (a[2] >= near) != (b[2] >= near):
            out.append(a + (near - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out)


def render_camera(cam_pose: np.ndarray, intrinsic: Tuple[float, float, float], boxes: dict,
                  num_agents: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast one pinhole camera (camera-to-scene ``cam_pose``) against ground and boxes.

    Returns the BGR image (900, 1600, 3) uint8, the camera-frame z depth (900, 1600) float64 (inf
    where nothing is hit), the visible pixel count and the projected pixel area of every agent.
    """
    f, cx, cy = intrinsic
    xn, yn = (np.arange(IMG_W) - cx) / f, (np.arange(IMG_H) - cy) / f
    xn32, yn32 = xn.astype(np.float32)[None], yn.astype(np.float32)[:, None]
    rot, origin = cam_pose[:3, :3], cam_pose[:3, 3]
    # Ground: per plane the rate n . d is separable in the pixel coordinates.
    n_cam, g0 = GROUND_N @ rot, GROUND_N @ origin + GROUND_C
    zbuf = np.full((IMG_H, IMG_W), np.inf, np.float32)
    for k in range(len(g0)):
        rate = np.float32(n_cam[k, 0]) * xn32 + np.float32(n_cam[k, 1]) * yn32 + np.float32(
            n_cam[k, 2])
        z = np.full_like(zbuf, np.inf)
        np.divide(-g0[k], rate, out=z, where=rate < -1e-9)
        np.minimum(zbuf, z, out=zbuf)
    zbuf[zbuf > 400.0] = np.inf
    owner = np.where(np.isfinite(zbuf), HIT_GROUND, HIT_NONE).astype(np.int32)
    face_id, face_colours = np.full((IMG_H, IMG_W), -1, np.int32), []
    area = np.zeros(num_agents)
    sun = np.array([0.4, -0.3, 0.86]) / np.linalg.norm([0.4, -0.3, 0.86])
    for b in range(len(boxes['kind'])):
        c, r, h = boxes['centre'][b], boxes['rot'][b], boxes['half'][b]
        if rot[:, 2] @ (c - origin) < -np.linalg.norm(h):
            continue  # wholly behind the camera
        for (axis, sign), quad in zip(_FACES, _FACE_QUADS):
            n_w = r[:, axis] * sign
            if n_w @ (origin - (c + n_w * h[axis])) <= 0:
                continue  # back face
            poly = _clip_near(((c + (quad * h) @ r.T) - origin) @ rot)
            if len(poly) < 3:
                continue
            uv = poly[:, :2] / poly[:, 2:3] * f + (cx, cy)
            x0, y0 = np.maximum(np.floor(uv.min(0)), 0).astype(int)
            x1 = int(min(np.ceil(uv[:, 0].max()) + 1, IMG_W))
            y1 = int(min(np.ceil(uv[:, 1].max()) + 1, IMG_H))
            if x0 >= x1 or y0 >= y1:
                continue
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            pts = np.round((uv - (x0, y0)) * 16).astype(np.int32)  # 4 bits of sub-pixel precision
            cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
            n_c = rot.T @ n_w
            with np.errstate(divide='ignore', invalid='ignore'):
                z = (n_c @ poly[0]) / (n_c[0] * xn[None, x0:x1] + n_c[1] * yn[y0:y1, None] + n_c[2])
            inside = mask.astype(bool) & (z > 0)
            upd = inside & (z < zbuf[y0:y1, x0:x1])
            if boxes['kind'][b] >= 0:
                area[boxes['kind'][b]] += inside.sum()
            zbuf[y0:y1, x0:x1][upd] = z[upd]
            owner[y0:y1, x0:x1][upd] = boxes['kind'][b]
            face_id[y0:y1, x0:x1][upd] = len(face_colours)
            shade = 0.5 + 0.5 * max(0.0, float(n_w @ sun))
            face_colours.append(boxes['colour'][b] * shade)
    ray_norm = np.sqrt(xn32 ** 2 + yn32 ** 2 + np.float32(1.0))
    elev = (np.float32(rot[2, 0]) * xn32 + np.float32(rot[2, 1]) * yn32 + np.float32(rot[2, 2]))
    mix = np.clip(elev * (3.0 / ray_norm), 0.0, 1.0)[..., None]
    img = SKY_HORIZON + (SKY_ZENITH - SKY_HORIZON) * mix  # (H, W, 3) float32
    flat = img.reshape(-1, 3)
    idx = np.flatnonzero(owner == HIT_GROUND)
    rows, cols = np.divmod(idx, IMG_W)
    z = zbuf.ravel()[idx].astype(np.float64)
    px = origin[0] + z * (rot[0, 0] * xn[cols] + rot[0, 1] * yn[rows] + rot[0, 2])
    py = origin[1] + z * (rot[1, 0] * xn[cols] + rot[1, 1] * yn[rows] + rot[1, 2])
    # Cheap deterministic speckle on 0.25 m cells, so the ground has some texture.
    hashed = np.sin(np.floor(px * 4) * 12.9898 + np.floor(py * 4) * 78.233) * 43758.5453
    speckle = (0.92 + 0.16 * (hashed - np.floor(hashed))).astype(np.float32)
    flat[idx] = MATERIAL_BGR[ground_material(px, py)] * speckle[:, None]
    if face_colours:
        idx = np.flatnonzero(face_id >= 0)
        flat[idx] = np.array(face_colours, np.float32)[face_id.ravel()[idx]]
    hit = np.isfinite(zbuf)
    fog = 1.0 - np.exp(-np.where(hit, zbuf, 0.0) * ray_norm / 350.0)
    img += fog[..., None] * (SKY_HORIZON - img)
    visible = np.bincount(owner[owner >= 0], minlength=num_agents)[:num_agents]
    return np.clip(img, 0, 255).astype(np.uint8), zbuf.astype(np.float64), visible, area
