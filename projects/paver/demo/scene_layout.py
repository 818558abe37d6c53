"""Layout of PAVER's synthetic demo scenes: road, ground, ego motion, traffic.

Frames: the *scene* frame has the road start at the origin heading +x, z up;
the ego frame is nuScenes' (+x forward, +y left, origin on the ground under
the rear axle); the LiDAR frame +x right, +y forward. A scene's geometry is
a :class:`SceneLayout`: the road is a circle arc of signed curvature
(positive: left turn), the ground the maximum of a few planes, and a list of
agents placed along the road. :data:`DEMO_LAYOUT` is the original demo scene
(curvature ``KAPPA``, flat then rising ground, ``AGENTS``); every function
takes ``layout`` and defaults to it. :func:`generate_layout` draws other
layouts (curvature and direction of the turn, ground profile, global yaw,
the traffic) from a random generator. The sensors (:mod:`.lidar_raycast`,
:mod:`.camera_render`) cast their rays exactly against a layout's ground and
the oriented boxes of :func:`box_set`.

numpy only.
"""
from dataclasses import dataclass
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


@dataclass(frozen=True)
class SceneLayout:
    """The geometry of one demo scene (the ego motion is every scene's).

    Args:
        curvature (float): Signed road curvature, 1/m (positive: the road
            turns left); not 0 (the road is a circle arc).
        ground_slope0 (float): dz/dx of the ground before the first kink.
        ground_kinks (tuple): ``(x_k, a_k)`` pairs: from scene x = x_k (m)
            on the ground has slope a_k; x_k increasing and a_k larger than
            the slope before it (the ground stays convex, see
            :meth:`ground_planes`).
        scene_yaw (float): Yaw (rad) of the scene frame in the global frame.
        agents (tuple): Annotated agents as ``AGENTS`` lists them.
    """
    curvature: float = KAPPA
    ground_slope0: float = 0.0
    ground_kinks: Tuple[Tuple[float, float], ...] = GROUND_KINKS
    scene_yaw: float = SCENE_YAW
    agents: Tuple[tuple, ...] = AGENTS

    def __post_init__(self) -> None:
        if self.curvature == 0.0:
            raise ValueError('SceneLayout.curvature must not be 0 (the road '
                             'is a circle arc)')
        slopes = [self.ground_slope0] + [a for _, a in self.ground_kinks]
        xs = [x for x, _ in self.ground_kinks]
        if np.any(np.diff(slopes) <= 0) or np.any(np.diff(xs) <= 0):
            raise ValueError(
                'SceneLayout.ground_kinks must have increasing x and '
                f'slopes above ground_slope0 (convex ground), got '
                f'ground_slope0={self.ground_slope0}, '
                f'ground_kinks={self.ground_kinks}')

    def ground_planes(self) -> Tuple[np.ndarray, np.ndarray]:
        """Ground z = max_k(a_k x + b_k), scene frame, as half-spaces
        n_k . p + c_k >= 0, shapes (K, 3) and (K,).

        A maximum of planes is convex, so a ray from above leaves the free
        space at the first plane it crosses: exact, vectorised ray casting
        without iteration.
        """
        a_prev, b_prev = self.ground_slope0, 0.0
        planes = [(a_prev, b_prev)]
        for x_k, a_k in self.ground_kinks:
            h_k = a_prev * x_k + b_prev
            a_prev, b_prev = a_k, h_k - a_k * x_k
            planes.append((a_prev, b_prev))
        ab = np.array(planes)
        return np.stack(
            [-ab[:, 0], np.zeros(len(ab)),
             np.ones(len(ab))], 1), -ab[:, 1]


DEMO_LAYOUT = SceneLayout()
GROUND_N, GROUND_C = DEMO_LAYOUT.ground_planes()


def generate_layout(rng: np.random.Generator,
                    turn: Optional[float] = None) -> SceneLayout:
    """Draw a demo scene layout: the turn's direction and curvature
    (0.002 to 0.01 1/m), a convex ground profile (falling, flat or rising,
    slopes -3 % to +8 %), the global yaw and the traffic (a lead car, maybe
    a follower, 1 to 3 oncoming vehicles, 4 to 8 parked vehicles, 2 to 4
    pedestrians, maybe cones and a barrier), all along the road within the
    first 110 m.

    Args:
        rng (np.random.Generator): The only source of randomness.
        turn (float, optional): 1.0 for a left turn, -1.0 for a right turn;
            None draws it.

    Returns:
        SceneLayout: A valid layout (see :class:`SceneLayout`).
    """
    side = rng.choice((-1.0, 1.0))
    if turn is not None:
        if turn not in (-1.0, 1.0):
            raise ValueError(f'generate_layout: turn must be 1.0 (left) or '
                             f'-1.0 (right), got {turn!r}')
        side = turn
    curvature = float(side * rng.uniform(0.002, 0.01))
    slope0 = float(rng.uniform(-0.03, 0.01))
    kinks_x = np.sort(rng.uniform(-5.0, 40.0, 3)) + (0.0, 1.0, 2.0)
    slopes = slope0 + np.cumsum(rng.uniform(0.005, 0.025, 3))
    kinks = tuple((float(x), float(a)) for x, a in zip(kinks_x, slopes))
    car = ('vehicle.car', (1.85, 4.5, 1.55))
    agents = [('vehicle.car', 'vehicle.moving', float(rng.uniform(12,
                                                                  30)), 0.0,
               float(rng.uniform(6.0, 9.0)), False, car[1])]
    if rng.uniform() < 0.5:
        agents.append(
            ('vehicle.car', 'vehicle.moving', float(rng.uniform(-20, -9)), 0.0,
             float(rng.uniform(5.0, 7.0)), False, (1.8, 4.3, 1.5)))
    s_on = np.sort(rng.uniform(15.0, 110.0, int(rng.integers(1, 4))))
    for j, s0 in enumerate(s_on + 15.0 * np.arange(len(s_on))):
        bus = j == len(s_on) - 1 and rng.uniform() < 0.4
        agents.append(
            ('vehicle.bus.rigid' if bus else 'vehicle.car', 'vehicle.moving',
             float(s0), 3.5, -float(rng.uniform(7.0, 10.0)), True,
             (2.9, 11.5, 3.4) if bus else (1.9, 4.7, 1.6)))
    s_park = np.sort(rng.uniform(-15.0, 70.0, int(rng.integers(4, 9))))
    for j, s0 in enumerate(s_park + 7.0 * np.arange(len(s_park))):
        truck = rng.uniform() < 0.2
        agents.append(
            ('vehicle.truck' if truck else 'vehicle.car', 'vehicle.parked',
             float(s0), -3.0, 0.0, bool(rng.uniform() < 0.3),
             (2.5, 7.5, 3.2) if truck else (1.85, 4.5, 1.55)))
    for _ in range(int(rng.integers(2, 5))):
        moving = rng.uniform() < 0.6
        side = rng.choice((-1.0, 1.0))
        agents.append(
            ('human.pedestrian.adult',
             'pedestrian.moving' if moving else 'pedestrian.standing',
             float(rng.uniform(5.0,
                               50.0)), float(side * rng.uniform(6.0, 7.5)),
             float(side * -1.2) if moving else 0.0, bool(side > 0), (0.6, 0.7,
                                                                     1.75)))
    if rng.uniform() < 0.5:
        s0 = float(rng.uniform(30.0, 80.0))
        for ds in (0.0, 3.0):
            agents.append(('movable_object.trafficcone', None, s0 + ds, -2.1,
                           0.0, False, (0.4, 0.4, 0.75)))
        agents.append(('movable_object.barrier', None, s0 + 7.0, -2.6, 0.0,
                       False, (0.5, 2.2, 1.0)))
    return SceneLayout(
        curvature=curvature,
        ground_slope0=slope0,
        ground_kinks=kinks,
        scene_yaw=float(rng.uniform(-np.pi, np.pi)),
        agents=tuple(agents))


def ground_height(x: np.ndarray,
                  layout: SceneLayout = DEMO_LAYOUT) -> np.ndarray:
    """Ground height (m) at scene x (m), any shape."""
    x = np.asarray(x, np.float64)
    normal, offset = layout.ground_planes()
    return np.max(-normal[:, 0] * x[..., None] - offset, axis=-1)


def ground_slope(x: float, layout: SceneLayout = DEMO_LAYOUT) -> float:
    """dz/dx of the ground at scene x."""
    normal, offset = layout.ground_planes()
    return float(-normal[np.argmax(-normal[:, 0] * x - offset), 0])


def road_point(
    s: ArrayLike,
    d: ArrayLike,
    layout: SceneLayout = DEMO_LAYOUT
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scene x, y (m) and heading (rad) at arc length s and lateral offset d
    (m, left positive) of the road; any broadcastable shapes."""
    kappa = layout.curvature
    radius, phi = 1.0 / kappa, np.asarray(s, np.float64) * kappa
    return (radius - d) * np.sin(phi), radius - (radius - d) * np.cos(phi), phi


def road_coords(
        x: np.ndarray,
        y: np.ndarray,
        layout: SceneLayout = DEMO_LAYOUT) -> Tuple[np.ndarray, np.ndarray]:
    """Arc length s and lateral offset d (m) of scene points (the road is a
    circle arc about (0, 1 / curvature))."""
    radius = 1.0 / layout.curvature
    # A right turn's centre lies at negative y: measure the angle and the
    # distance on the side of the centre the road runs on.
    side = 1.0 if radius > 0 else -1.0
    return (radius * np.arctan2(side * x, side * (radius - y)),
            radius - side * np.hypot(x, y - radius))


def ground_material(x: np.ndarray,
                    y: np.ndarray,
                    layout: SceneLayout = DEMO_LAYOUT) -> np.ndarray:
    """Material id of the ground at scene (x, y): lanes 3.5 m, parking
    strip, sidewalks, grass."""
    s, d = road_coords(x, y, layout)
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


def ego_pose(t: float, layout: SceneLayout = DEMO_LAYOUT) -> np.ndarray:
    """Ego-to-scene (4, 4) at time t (s): rear axle on the ground, on the
    road centre line, heading along the road and pitched so that both axles
    touch the ground."""
    s, _, _ = ego_motion(t)
    x, y, phi = road_point(s, 0.0, layout)
    xf, _, _ = road_point(s + WHEELBASE, 0.0, layout)
    z, zf = float(ground_height(x, layout)), float(ground_height(xf, layout))
    pitch = -np.arctan2(zf - z,
                        WHEELBASE)  # nose up is a negative rotation about +y
    c, s_ = np.cos(pitch), np.sin(pitch)
    rot_y = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    return make_pose(rot_z(float(phi)) @ rot_y, (float(x), float(y), z))


def mapped_area(layout: SceneLayout = DEMO_LAYOUT) -> np.ndarray:
    """Scene x, y (N, 2) of points bounding the mapped area: the road from
    s = -60 m to 160 m, 15 m to either side."""
    s, d = np.meshgrid(np.linspace(-60, 160, 23), (-15.0, 15.0))
    x, y, _ = road_point(s, d, layout)
    return np.stack([x.ravel(), y.ravel()], 1)


def scene_to_global(layout: SceneLayout = DEMO_LAYOUT) -> np.ndarray:
    """Scene-to-global 4x4 that puts the mapped area at positive global
    coordinates."""
    rot = rot_z(layout.scene_yaw)
    xy = mapped_area(layout) @ rot[:2, :2].T
    return make_pose(rot, (20.0 - xy[:, 0].min(), 20.0 - xy[:, 1].min(), 0.0))


def _jitter_colour(rng: np.random.Generator, base: Sequence[int]) -> List[int]:
    return [int(np.clip(c + rng.integers(-12, 13), 0, 255)) for c in base]


def build_world(seed: int,
                layout: SceneLayout = DEMO_LAYOUT) -> Dict[str, list]:
    """Agents (annotated, maybe moving) of ``layout`` jittered by ``seed``
    and static boxes (buildings, lamp posts) drawn from it."""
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
    for cat, attr, s0, d, speed, reverse, size in layout.agents:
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
            x, y, phi = road_point(s + length / 2, side * (10.5 + depth / 2),
                                   layout)
            base = float(ground_height(
                x, layout)) - 4.0  # reach below the sloped ground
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
            x, y, phi = road_point(s, d, layout)
            statics.append(
                dict(
                    centre=(float(x), float(y),
                            float(ground_height(x, layout)) + 3.0),
                    yaw=float(phi),
                    lwh=(0.25, 0.25, 6.0),
                    refl=60.0,
                    colour=[90, 90, 95]))
    return dict(agents=agents, statics=statics)


def agent_state(
        agent: dict,
        t: float,
        layout: SceneLayout = DEMO_LAYOUT
) -> Tuple[np.ndarray, float, np.ndarray]:
    """Scene centre (3,), yaw (rad) and velocity (3,) of an agent at time
    t (s)."""
    x, y, phi = road_point(agent['s0'] + agent['speed'] * t, agent['d'],
                           layout)
    phi = float(phi)
    centre = np.array([x, y, ground_height(x, layout) + agent['size'][2] / 2])
    speed = agent['speed'] * (1.0 - agent['d'] * layout.curvature
                              )  # ds/dt at lateral offset d
    vel = np.array([speed * np.cos(phi), speed * np.sin(phi), 0.0])
    vel[2] = ground_slope(float(x), layout) * vel[0]
    return centre, phi + (np.pi if agent['reverse'] else 0.0), vel


def box_set(agents: Sequence[dict],
            statics: Sequence[dict],
            t: float,
            lidar_pose: Optional[np.ndarray] = None,
            layout: SceneLayout = DEMO_LAYOUT) -> Dict[str, np.ndarray]:
    """Oriented boxes at time t.

    Returns centres (M, 3), rotations (M, 3, 3), half sizes (M, 3) along the
    box axes (x = length), kinds (M,) (agent index or HIT_*), reflectivity
    (M,) and colour (M, 3). With ``lidar_pose`` (LiDAR-to-scene) the ego body
    boxes are added (for the LiDAR only).
    """
    cen, rot, half, kind, refl, colour = [], [], [], [], [], []
    for i, agent in enumerate(agents):
        c, yaw, _ = agent_state(agent, t, layout)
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
