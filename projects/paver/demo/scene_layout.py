"""Layout of PAVER's synthetic demo scene: road, ground, ego motion, traffic.

Frames: the *scene* frame has the road start at the origin heading +x, z up;
the ego frame is nuScenes' (+x forward, +y left, origin on the ground under
the rear axle); the LiDAR frame +x right, +y forward. The road is a circle
arc of curvature ``KAPPA`` (left turn); the ground is the maximum of a few
planes (flat, then rising). The sensors (:mod:`.lidar_raycast`,
:mod:`.camera_render`) cast their rays exactly against this ground and the
oriented boxes of :func:`box_set`.

numpy only.
"""
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike

# Ego body in the LiDAR frame as (centre, size): roof and sensor mount 0.25 m
# below the sensor, lower body of the 4.084 x 1.85 m Renault Zoe. They give
# the roof returns real sweeps have (about a quarter of the points within 2 m
# of the sensor).
EGO_BODY = (((0.0, -0.175, -0.6), (1.1, 1.15, 0.7)), ((0.0, 0.40, -1.22),
                                                      (1.85, 4.08, 0.56)))
SPEED0, ACCEL, SPEED1 = 5.0, 2.0 / 3.0, 8.0  # m/s, m/s^2, m/s
# Road curvature (1/m, to the left), ego wheelbase (m).
KAPPA, WHEELBASE = 0.003, 2.588
# (scene x in m, slope from there on).
GROUND_KINKS = ((4.0, 0.015), (8.0, 0.03), (12.0, 0.05))
# Global frame = scene frame rotated by this yaw (rad), then shifted.
SCENE_YAW = 0.35
ASPHALT, MARKING, SIDEWALK, GRASS = 0, 1, 2, 3
# Annotated agents: category, attribute, arc length s0 (m) at t = 0, lateral
# offset d (m, left positive, ego lane centre 0), speed along the road (m/s),
# faces against the road, size (w, l, h).
AGENTS = (
    ('vehicle.car', 'vehicle.moving', 18.0, 0.0, 7.5, False,
     (1.85, 4.5, 1.55)),  # lead car
    ('vehicle.car', 'vehicle.moving', -12.0, 0.0, 6.0, False,
     (1.8, 4.3, 1.5)),  # follower
    ('vehicle.car', 'vehicle.moving', 62.0, 3.5, -9.0, True,
     (1.9, 4.7, 1.6)),  # oncoming
    ('vehicle.car', 'vehicle.moving', -30.0, 3.5, -8.0, True, (1.85, 4.4,
                                                               1.5)),
    ('vehicle.bus.rigid', 'vehicle.moving', 105.0, 3.5, -8.0, True, (2.9, 11.5,
                                                                     3.4)),
    ('vehicle.car', 'vehicle.parked', -8.0, -3.0, 0.0, False, (1.8, 4.4, 1.5)),
    ('vehicle.car', 'vehicle.parked', 11.0, -3.0, 0.0, False, (1.85, 4.6,
                                                               1.6)),
    ('vehicle.car', 'vehicle.parked', 19.0, -3.0, 0.0, True, (1.8, 4.3, 1.5)),
    ('vehicle.car', 'vehicle.parked', 33.0, -3.0, 0.0, False, (1.9, 4.8, 1.7)),
    ('vehicle.car', 'vehicle.parked', 41.0, -3.0, 0.0, False, (1.8, 4.2, 1.5)),
    ('vehicle.truck', 'vehicle.parked', 55.0, -3.1, 0.0, False, (2.5, 7.5,
                                                                 3.2)),
    ('human.pedestrian.adult', 'pedestrian.moving', 24.0, -6.0, 1.3, False,
     (0.65, 0.7, 1.75)),
    ('human.pedestrian.adult', 'pedestrian.standing', 40.0, -7.0, 0.0, True,
     (0.6, 0.6, 1.7)),
    ('human.pedestrian.adult', 'pedestrian.moving', 16.0, 6.8, -1.2, True,
     (0.6, 0.7, 1.8)),
    ('movable_object.trafficcone', None, 70.0, -2.1, 0.0, False, (0.4, 0.4,
                                                                  0.75)),
    ('movable_object.trafficcone', None, 73.0, -2.1, 0.0, False, (0.4, 0.4,
                                                                  0.75)),
    ('movable_object.barrier', None, 77.0, -2.6, 0.0, False, (0.5, 2.2, 1.0)),
)
# Kind codes of a ray hit besides agent indices (>= 0).
HIT_GROUND, HIT_NONE, HIT_EGO, HIT_STATIC = -1, -2, -3, -4


def _ground_planes() -> Tuple[np.ndarray, np.ndarray]:
    """Ground z = max_k(a_k x + b_k), scene frame, as half-spaces
    n_k . p + c_k >= 0, shapes (K, 3) and (K,).

    A maximum of planes is convex, so a ray from above leaves the free space
    at the first plane it crosses: exact, vectorised ray casting without
    iteration.
    """
    planes, a_prev, b_prev = [(0.0, 0.0)], 0.0, 0.0
    for x_k, a_k in GROUND_KINKS:
        h_k = a_prev * x_k + b_prev
        a_prev, b_prev = a_k, h_k - a_k * x_k
        planes.append((a_prev, b_prev))
    ab = np.array(planes)
    return np.stack([-ab[:, 0], np.zeros(len(ab)),
                     np.ones(len(ab))], 1), -ab[:, 1]


GROUND_N, GROUND_C = _ground_planes()


def ground_height(x: np.ndarray) -> np.ndarray:
    """Ground height (m) at scene x (m), any shape."""
    x = np.asarray(x, np.float64)
    return np.max(-GROUND_N[:, 0] * x[..., None] - GROUND_C, axis=-1)


def ground_slope(x: float) -> float:
    """dz/dx of the ground at scene x."""
    return float(-GROUND_N[np.argmax(-GROUND_N[:, 0] * x - GROUND_C), 0])


def road_point(s: ArrayLike,
               d: ArrayLike) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scene x, y (m) and heading (rad) at arc length s and lateral offset d
    (m, left positive) of the road; any broadcastable shapes."""
    radius, phi = 1.0 / KAPPA, np.asarray(s, np.float64) * KAPPA
    return (radius - d) * np.sin(phi), radius - (radius - d) * np.cos(phi), phi


def road_coords(x: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Arc length s and lateral offset d (m) of scene points (the road is a
    circle arc)."""
    radius = 1.0 / KAPPA
    return radius * np.arctan2(x, radius - y), radius - np.hypot(x, y - radius)


def ground_material(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Material id of the ground at scene (x, y): lanes 3.5 m, parking
    strip, sidewalks, grass."""
    s, d = road_coords(x, y)
    mat = np.full(d.shape, GRASS, np.int64)
    mat[(d >= -7.5) & (d <= 8.5)] = SIDEWALK
    mat[(d >= -4.25) & (d <= 5.25)] = ASPHALT
    line = (np.abs(d + 1.75) < 0.075) | (np.abs(d - 5.25) < 0.075)
    line |= (np.abs(d - 1.75) < 0.075) & (np.mod(s, 8.0) < 3.0
                                          )  # dashed 3 m on, 5 m off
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
    """Arc length (m), speed (m/s) and acceleration (m/s^2) of the ego at
    time t (s)."""
    t1 = (SPEED1 - SPEED0) / ACCEL
    if t <= t1:
        return SPEED0 * t + 0.5 * ACCEL * t * t, SPEED0 + ACCEL * t, ACCEL
    return SPEED0 * t1 + 0.5 * ACCEL * t1 * t1 + SPEED1 * (t - t1), SPEED1, 0.0


def ego_pose(t: float) -> np.ndarray:
    """Ego-to-scene (4, 4) at time t (s): rear axle on the ground, on the
    road centre line, heading along the road and pitched so that both axles
    touch the ground."""
    s, _, _ = ego_motion(t)
    x, y, phi = road_point(s, 0.0)
    xf, _, _ = road_point(s + WHEELBASE, 0.0)
    z, zf = float(ground_height(x)), float(ground_height(xf))
    pitch = -np.arctan2(zf - z,
                        WHEELBASE)  # nose up is a negative rotation about +y
    c, s_ = np.cos(pitch), np.sin(pitch)
    rot_y = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    return make_pose(rot_z(float(phi)) @ rot_y, (float(x), float(y), z))


def scene_to_global() -> np.ndarray:
    """Scene-to-global 4x4 that puts the mapped area at positive global
    coordinates."""
    s, d = np.meshgrid(np.linspace(-60, 160, 23), (-15.0, 15.0))
    x, y, _ = road_point(s, d)
    xy = np.stack([x.ravel(), y.ravel()], 1) @ rot_z(SCENE_YAW)[:2, :2].T
    return make_pose(
        rot_z(SCENE_YAW), (20.0 - xy[:, 0].min(), 20.0 - xy[:, 1].min(), 0.0))


def _jitter_colour(rng: np.random.Generator, base: Sequence[int]) -> List[int]:
    return [int(np.clip(c + rng.integers(-12, 13), 0, 255)) for c in base]


def build_world(seed: int) -> Dict[str, list]:
    """Agents (annotated, maybe moving) and static boxes (buildings, lamp
    posts) for a seed."""
    rng = np.random.default_rng(seed)
    car_palette = ((40, 40, 180), (180, 90, 30), (200, 200, 200), (35, 35, 35),
                   (60, 150, 220), (230, 230, 235), (60, 110, 60))
    fixed = {
        'vehicle.bus.rigid': (40, 170, 230),
        'vehicle.truck': (205, 200, 195),
        'human.pedestrian.adult': (110, 60, 150),
        'movable_object.trafficcone': (0, 110, 255),
        'movable_object.barrier': (40, 200, 230)
    }
    agents = []
    for cat, attr, s0, d, speed, reverse, size in AGENTS:
        moving = speed != 0.0
        s0 = s0 + rng.uniform(-1.0, 1.0) if moving else s0 + rng.uniform(
            -0.8, 0.8)
        d = d if moving else d + rng.uniform(
            -0.15, 0.15)  # moving agents keep their lane
        size = [
            float(v) for v in np.asarray(size) * rng.uniform(0.95, 1.05, 3)
        ]
        base = fixed.get(cat, car_palette[int(rng.integers(len(car_palette)))])
        refl = {'vehicle': 45.0, 'human': 22.0}.get(cat.split('.')[0], 140.0)
        agents.append(
            dict(
                category=cat,
                attribute=attr,
                s0=float(s0),
                d=float(d),
                speed=speed,
                reverse=reverse,
                size=size,
                colour=_jitter_colour(rng, base),
                refl=refl * rng.uniform(0.8, 1.2)))
    statics = []
    facades = ((150, 160, 175), (120, 130, 150), (170, 170, 160),
               (110, 120, 125), (140, 150, 190))
    for side in (-1.0, 1.0):
        s = -100.0 + rng.uniform(0.0, 5.0)
        while s < 230.0:
            length, depth, height = rng.uniform(10, 25), rng.uniform(
                8, 14), rng.uniform(5, 16)
            x, y, phi = road_point(s + length / 2, side * (10.5 + depth / 2))
            base = float(
                ground_height(x)) - 4.0  # reach below the sloped ground
            statics.append(
                dict(
                    centre=(float(x), float(y), base + (height + 4.0) / 2),
                    yaw=float(phi),
                    lwh=(length, depth, height + 4.0),
                    refl=30.0,
                    colour=_jitter_colour(rng, facades[int(rng.integers(5))])))
            s += length + rng.uniform(3.0, 8.0)
    for s in np.arange(-80.0, 220.0, 25.0):
        for d in (-4.8, 5.8):
            x, y, phi = road_point(s, d)
            statics.append(
                dict(
                    centre=(float(x), float(y), float(ground_height(x)) + 3.0),
                    yaw=float(phi),
                    lwh=(0.25, 0.25, 6.0),
                    refl=60.0,
                    colour=[90, 90, 95]))
    return dict(agents=agents, statics=statics)


def agent_state(agent: dict, t: float) -> Tuple[np.ndarray, float, np.ndarray]:
    """Scene centre (3,), yaw (rad) and velocity (3,) of an agent at time
    t (s)."""
    x, y, phi = road_point(agent['s0'] + agent['speed'] * t, agent['d'])
    phi = float(phi)
    centre = np.array([x, y, ground_height(x) + agent['size'][2] / 2])
    speed = agent['speed'] * (1.0 - agent['d'] * KAPPA
                              )  # ds/dt at lateral offset d
    vel = np.array([speed * np.cos(phi), speed * np.sin(phi), 0.0])
    vel[2] = ground_slope(float(x)) * vel[0]
    return centre, phi + (np.pi if agent['reverse'] else 0.0), vel


def box_set(agents: Sequence[dict],
            statics: Sequence[dict],
            t: float,
            lidar_pose: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Oriented boxes at time t.

    Returns centres (M, 3), rotations (M, 3, 3), half sizes (M, 3) along the
    box axes (x = length), kinds (M,) (agent index or HIT_*), reflectivity
    (M,) and colour (M, 3). With ``lidar_pose`` (LiDAR-to-scene) the ego body
    boxes are added (for the LiDAR only).
    """
    cen, rot, half, kind, refl, colour = [], [], [], [], [], []
    for i, agent in enumerate(agents):
        c, yaw, _ = agent_state(agent, t)
        w, l, h = agent['size']
        cen.append(c), rot.append(rot_z(yaw)), half.append(
            (l / 2, w / 2, h / 2))
        kind.append(i), refl.append(agent['refl']), colour.append(
            agent['colour'])
    for st in statics:
        cen.append(st['centre']), rot.append(rot_z(st['yaw'])), half.append(
            np.array(st['lwh']) / 2)
        kind.append(HIT_STATIC), refl.append(st['refl']), colour.append(
            st['colour'])
    if lidar_pose is not None:
        for c, size in EGO_BODY:
            cen.append(lidar_pose[:3, :3] @ c + lidar_pose[:3, 3]), rot.append(
                lidar_pose[:3, :3])
            half.append(np.array(size) /
                        2), kind.append(HIT_EGO), refl.append(5.0)
            colour.append((0, 0, 0))
    return dict(
        centre=np.array(cen, np.float64),
        rot=np.array(rot),
        half=np.array(half, np.float64),
        kind=np.array(kind),
        refl=np.array(refl),
        colour=np.array(colour, np.float32))
