"""The demo scenes' LiDAR: an instantaneous 32-beam sweep, ray-cast exactly.

numpy only.
"""
from typing import Tuple

import numpy as np

from .scene_layout import (DEMO_LAYOUT, HIT_GROUND, HIT_NONE, SceneLayout,
                           ground_material)

# HDL-32E; ring 0 is the lowest beam.
BEAM_ELEVATIONS_DEG = np.linspace(-30.67, 10.67, 32)
NUM_COLUMNS, AZIMUTH_START_DEG, LIDAR_MAX_RANGE = 1084, -98.0, 70.0
# LiDAR intensity at normal incidence per ground material.
MATERIAL_REFL = np.array([9.0, 85.0, 25.0, 14.0])


def _cast_boxes(
        origin: np.ndarray,
        dirs: np.ndarray,
        boxes: dict,
        chunk: int = 8192) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slab test of rays from one origin (3,) along unit ``dirs`` (N, 3)
    against oriented boxes.

    Returns the distance to the nearest entry (N,) (inf: no box), its box
    index (N,) and the outward normal (N, 3) of the face hit, all in the frame
    of ``origin``.
    """
    n = len(dirs)
    t_best, box_best, normal = np.full(n, np.inf), np.full(n, -1), np.zeros(
        (n, 3))
    if len(boxes['kind']) == 0:
        return t_best, box_best, normal
    o_loc = np.einsum('mji,mj->mi', boxes['rot'],
                      origin - boxes['centre'])  # (M, 3)
    num = len(o_loc)
    rot_cols = boxes['rot'].transpose(1, 0, 2).reshape(
        3, num * 3)  # d_loc via one matmul
    for start in range(0, n, chunk):
        d_loc = (dirs[start:start + chunk] @ rot_cols).reshape(-1, num,
                                                               3)  # (n, M, 3)
        with np.errstate(divide='ignore', invalid='ignore'):
            inv = 1.0 / d_loc
            t1, t2 = (-boxes['half'] - o_loc) * inv, (boxes['half'] -
                                                      o_loc) * inv
        near = np.minimum(t1, t2)
        t_min, t_max = near.max(-1), np.maximum(t1, t2).min(-1)
        t_hit = np.where((t_max >= t_min) & (t_min > 1e-6), t_min, np.inf)
        m = np.argmin(t_hit, 1)
        rows = np.arange(len(m))
        t_best[start:start + chunk], box_best[start:start +
                                              chunk] = t_hit[rows, m], m
        axis = np.argmax(near[rows, m], 1)
        sign = -np.sign(d_loc[rows, m, axis])
        normal[start:start + chunk] = boxes['rot'][m, :, axis] * sign[:, None]
    return t_best, box_best, normal


def lidar_sweep(
        lidar_pose: np.ndarray,
        boxes: dict,
        rng: np.random.Generator,
        layout: SceneLayout = DEMO_LAYOUT) -> Tuple[np.ndarray, np.ndarray]:
    """Ray-cast one instantaneous 32-beam sweep.

    Args:
        lidar_pose (np.ndarray): LiDAR-to-scene transform, shape (4, 4).
        boxes (dict): ``box_set`` at the sweep time, with the ego body.
        rng (np.random.Generator): Range noise (1 cm), intensity noise,
            no-return points.
        layout (SceneLayout): The ground the rays hit.

    Returns:
        tuple: Points (34688, 5) float32, LiDAR frame: x, y, z (m),
        intensity (0-255), ring (0 lowest beam), ordered column by column;
        hit kind per point (34688,) int (agent index, or HIT_GROUND /
        HIT_NONE / HIT_EGO / HIT_STATIC).
    """
    az = np.radians(AZIMUTH_START_DEG +
                    np.arange(NUM_COLUMNS) * 360.0 / NUM_COLUMNS)
    az, el = np.meshgrid(
        az, np.radians(BEAM_ELEVATIONS_DEG), indexing='ij')  # column-major
    az, el = az.ravel(), el.ravel()
    dirs_l = np.stack(
        [np.sin(az) * np.cos(el),
         np.cos(az) * np.cos(el),
         np.sin(el)], 1)
    rot, origin = lidar_pose[:3, :3], lidar_pose[:3, 3]
    dirs = dirs_l @ rot.T
    # Cull boxes that cannot be reached within the range.
    reach = np.linalg.norm(
        boxes['centre'] - origin, axis=1) - np.linalg.norm(
            boxes['half'], axis=1)
    near = {k: v[reach < LIDAR_MAX_RANGE] for k, v in boxes.items()}
    t_box, idx, n_box = _cast_boxes(origin, dirs, near)
    ground_n, ground_c = layout.ground_planes()
    rate = dirs @ ground_n.T  # (N, K)
    with np.errstate(divide='ignore'):
        t_pl = np.where(rate < -1e-12, -(ground_n @ origin + ground_c) / rate,
                        np.inf)
    k = np.argmin(t_pl, 1)
    t_gr = t_pl[np.arange(len(k)), k]
    use_box = t_box < t_gr
    t = np.where(use_box, t_box, t_gr)
    kind = np.where(use_box, near['kind'][np.maximum(idx, 0)], HIT_GROUND)
    n_gr = ground_n[k] / np.linalg.norm(ground_n[k], axis=1, keepdims=True)
    normal = np.where(use_box[:, None], n_box, n_gr)
    hit_pts = origin + t[:, None] * dirs
    refl = np.where(use_box, near['refl'][np.maximum(idx, 0)], 0.0)
    ground = ~use_box & np.isfinite(t)
    refl[ground] = MATERIAL_REFL[ground_material(hit_pts[ground, 0],
                                                 hit_pts[ground, 1], layout)]
    miss = ~np.isfinite(t) | (t > LIDAR_MAX_RANGE)
    kind[miss] = HIT_NONE
    cos_inc = np.abs(np.sum(normal * dirs, 1))
    intensity = np.round(refl * (0.3 + 0.7 * cos_inc) +
                         rng.uniform(0, 2, len(t)))
    rng_noise = np.clip(rng.normal(0.0, 0.01, len(t)), -0.03, 0.03)
    pts = dirs_l * np.where(miss, 1.0, t + rng_noise)[:, None]
    # Rays without a return: near-zero points below the sensor, as in real
    # nuScenes sweeps.
    r0 = rng.uniform(0.1, 0.45, int(miss.sum()))
    flat = np.stack(
        [np.sin(az[miss]),
         np.cos(az[miss]), -0.4 * np.ones(len(r0))], 1)
    pts[miss] = flat / np.linalg.norm(
        flat, axis=1, keepdims=True) * r0[:, None]
    intensity[miss] = 0.0
    ring = np.tile(np.arange(len(BEAM_ELEVATIONS_DEG)), NUM_COLUMNS)
    out = np.concatenate(
        [pts, np.clip(intensity, 0, 255)[:, None], ring[:, None]], 1)
    return out.astype(np.float32), kind
