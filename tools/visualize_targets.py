"""Draw PAVER's sparse action targets: one PNG per sample.

Each picture shows, on the BEV grid (LiDAR frame, +x right, +y forward):
the evidence map (UNKNOWN grey, FREE white, OCCUPIED black), the masked
action corridor (cyan tint), every rollout (thin lines from the ego origin),
the K lateral queries of every state coloured by the entry's targets (red =
risk, blue = unknown, green = free; grey crosses for out-of-range queries),
the ego footprint and, when the info file has them, the annotated boxes
(magenta outlines); optionally the front camera beside it.

Inputs (the same as the dataset reads, through ``PaverNuScenesDataset``):

- default: the real nuScenes frame ``../shared/data/nuscenes_demo`` (its
  mmdet3d v1.1 info ``.pkl``; it has no speed, so ``--speed``, default 7.5
  m/s, is used);
- ``--info``: any mmdet3d v1.1 or VAD info file (e.g. the demo scene
  ``data/paver_demo/vad_nuscenes_infos_temporal_val.pkl`` from
  ``tools/create_demo_data.py`` + ``tools/create_data.py``), speeds from the
  info unless ``--speed`` is given;
- a sample dict (``lidar_path`` or ``points``, ``lidar2ego``, ``ego_speed``)
  through :func:`render_sample` from Python.

Usage (from the project root)::

    .venv/bin/python tools/visualize_targets.py [--info FILE] [--camera]
        [--bev 100] [--speed 7.5] [--out-dir work_dirs/paver_targets_vis]
"""
import argparse
import glob
import os
import os.path as osp
import pickle
import sys
from typing import List, Optional, Sequence

import numpy as np

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

DEFAULT_DATA = osp.join(ROOT, '..', 'shared', 'data', 'nuscenes_demo')
PCR = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)


def target_steps(bev_hw: Sequence[int], seed: int = 0,
                 test_mode: bool = False) -> list:
    """The pipeline's target transforms with their default settings."""
    import projects.paver  # noqa: F401  (registers the transforms)
    from projects.paver.datasets.transforms import (ActionSampler,
                                                    LidarEvidenceTransform,
                                                    PaverActionTargets)
    return [
        LidarEvidenceTransform(point_cloud_range=PCR, bev_hw=tuple(bev_hw)),
        ActionSampler(seed=seed, test_mode=test_mode),
        PaverActionTargets(point_cloud_range=PCR)
    ]


def run_targets(sample: dict, steps: list) -> dict:
    """Load the sweep if needed and apply the target transforms."""
    results = dict(sample)
    if 'points' not in results:
        path = results.get('lidar_path') or results['lidar_points'][
            'lidar_path']
        if not osp.isfile(path):
            raise FileNotFoundError(f'LiDAR sweep not found: {path}')
        results['points'] = np.fromfile(path, np.float32).reshape(-1, 5)
    for step in steps:
        results = step(results)
    return results


def target_stats(results: dict) -> dict:
    """Coverage, forward share of the corridor, valid share and mean targets
    (from the audit's per-sample statistics)."""
    from projects.paver.evaluation.target_audit import sample_target_stats
    st = sample_target_stats(results, PCR)
    valid = max(st['num_valid'], 1)
    return dict(
        coverage=st['corridor_cells'] / st['num_cells'],
        forward=st['forward_cells'] / max(st['corridor_cells'], 1),
        valid=st['num_valid'] / st['num_entries'],
        risk=st['risk_sum'] / valid,
        unknown=st['unknown_sum'] / valid)


def _box_corners(box: Sequence[float]) -> np.ndarray:
    x, y, _, length, width, _, yaw = box[:7]
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]]) * [
        length / 2, width / 2
    ]
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def raw_boxes(info_file: str) -> dict:
    """token -> (N, 7) mmdet3d-convention LiDAR boxes, when the file has
    them (mmdet3d ``instances`` or VAD ``gt_boxes``)."""
    with open(info_file, 'rb') as f:
        data = pickle.load(f)
    out = {}
    for info in data.get('data_list', []):
        boxes = [i['bbox_3d'] for i in info.get('instances', [])]
        out[info['token']] = np.array(boxes).reshape(-1, 7)
    for info in data.get('infos', []):
        b = np.asarray(info.get('gt_boxes', np.zeros((0, 7))), np.float64)
        b = b.reshape(-1, b.shape[-1] if b.size else 7)[:, :7]
        # VAD: (x, y, z, w, l, h, -yaw - pi/2) -> (x, y, z, l, w, h, yaw)
        out[info['token']] = np.stack([
            b[:, 0], b[:, 1], b[:, 2], b[:, 4], b[:, 3], b[:, 5],
            -b[:, 6] - np.pi / 2
        ], 1) if len(b) else np.zeros((0, 7))
    return out


def render_sample(results: dict, out_file: str, boxes: Optional[np.ndarray] = None,
                  camera: bool = False) -> dict:
    """Draw one sample whose target keys are filled; returns its stats."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from projects.paver.visualization.bev_drawing import (draw_ego,
                                                          draw_evidence,
                                                          draw_rollouts)

    emap = results['evidence_map']
    mask = results['corridor_mask']
    stats = target_stats(results)
    front = None
    if camera:
        img = results.get('images', {}).get('CAM_FRONT', {}).get('img_path')
        if img and osp.isfile(img):
            import cv2
            front = cv2.imread(img)[..., ::-1]
    fig = plt.figure(figsize=(15 if front is not None else 7.5, 12))
    ax = fig.add_axes([0.06, 0.05, 0.42 if front is not None else 0.86, 0.88])
    draw_evidence(ax, emap, mask, PCR)
    if boxes is not None:
        for box in boxes:
            corners = _box_corners(box)
            ax.plot(corners[:, 0], corners[:, 1], color='m', lw=0.8)
    lidar2ego = np.asarray(results['lidar2ego'], np.float64)
    draw_ego(ax, lidar2ego)
    draw_rollouts(ax, results['action_centers'], lidar2ego)
    q = results['query_points']  # (S, T, K, 2)
    r = np.repeat(results['risk_target'][..., None], q.shape[2], -1)
    u = np.repeat(results['unknown_target'][..., None], q.shape[2], -1)
    colour = np.stack([r, np.clip(1 - r - u, 0, 1), u], -1).reshape(-1, 3)
    qf = q.reshape(-1, 2)
    inside = ((qf[:, 0] >= PCR[0]) & (qf[:, 0] < PCR[3])
              & (qf[:, 1] >= PCR[1]) & (qf[:, 1] < PCR[4]))
    ax.scatter(qf[inside, 0], qf[inside, 1], c=colour[inside], s=9,
               edgecolors='k', linewidths=0.2, zorder=3)
    ax.scatter(qf[~inside, 0], qf[~inside, 1], c='grey', marker='x', s=9,
               zorder=3)
    ax.set_xlabel('LiDAR x (m, right)')
    ax.set_ylabel('LiDAR y (m, forward)')
    ax.set_title(
        f"{results.get('token', '?')[:12]}  v0={results['ego_speed']:.1f} m/s "
        f"({results.get('speed_source', 'given')})\n"
        f"evidence {emap.shape[0]}x{emap.shape[1]}; corridor "
        f"{100 * stats['coverage']:.2f} % of cells, {100 * stats['forward']:.0f}"
        f" % ahead; valid {100 * stats['valid']:.0f} %; mean r "
        f"{stats['risk']:.2f} u {stats['unknown']:.2f}", fontsize=9)
    if front is not None:
        cax = fig.add_axes([0.52, 0.3, 0.46, 0.4])
        cax.imshow(front)
        cax.set_axis_off()
        cax.set_title('CAM_FRONT', fontsize=9)
    os.makedirs(osp.dirname(osp.abspath(out_file)), exist_ok=True)
    fig.savefig(out_file, dpi=80)
    plt.close(fig)
    return stats


def load_samples(info_file: str, data_root: Optional[str]) -> List[dict]:
    """Sample dicts of an info file through the project's dataset class."""
    import projects.paver  # noqa: F401
    from projects.paver.datasets.paver_nuscenes_dataset import \
        PaverNuScenesDataset
    root = data_root if data_root is not None else osp.dirname(
        osp.abspath(info_file))
    dataset = PaverNuScenesDataset(ann_file=osp.abspath(info_file),
                                   data_root=root, pipeline=[],
                                   test_mode=True)
    return [dataset.get_data_info(i) for i in range(len(dataset))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--info', default=None,
                        help='info .pkl (default: the real nuScenes frame)')
    parser.add_argument('--data-root', default=None,
                        help='root for relative paths (default: the folder '
                        'of --info; data/paver_demo for its VAD infos)')
    parser.add_argument('--out-dir', default=osp.join(ROOT, 'work_dirs',
                                                      'paver_targets_vis'))
    parser.add_argument('--bev', type=int, default=100, choices=(100, 200))
    parser.add_argument('--speed', type=float, default=None,
                        help='override the ego speed, m/s (the real frame '
                        'has none: 7.5 is used there)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--test-mode', action='store_true',
                        help='no action noise (evaluation)')
    parser.add_argument('--camera', action='store_true',
                        help='put the front camera beside the BEV')
    parser.add_argument('--max-samples', type=int, default=20)
    args = parser.parse_args()

    info = args.info
    speed = args.speed
    if info is None:
        info, = glob.glob(osp.join(DEFAULT_DATA, '*.pkl'))
        speed = 7.5 if speed is None else speed
    samples = load_samples(info, args.data_root)[:args.max_samples]
    boxes = raw_boxes(info)
    steps = target_steps((args.bev, args.bev), args.seed, args.test_mode)
    all_stats = []
    for sample in samples:
        if speed is not None:
            sample['ego_speed'], sample['speed_source'] = speed, 'given'
        results = run_targets(sample, steps)
        out = osp.join(args.out_dir, f"{results['token']}_{args.bev}.png")
        stats = render_sample(results, out, boxes.get(results['token']),
                              camera=args.camera)
        all_stats.append(stats)
        print(f"{out}: v0 {results['ego_speed']:.2f} m/s "
              f"({results['speed_source']}), coverage "
              f"{100 * stats['coverage']:.2f} %, forward "
              f"{100 * stats['forward']:.1f} %, valid "
              f"{100 * stats['valid']:.1f} %, mean risk {stats['risk']:.3f}, "
              f"mean unknown {stats['unknown']:.3f}")
    if len(all_stats) > 1:
        cov = np.array([s['coverage'] for s in all_stats]) * 100
        fwd = np.array([s['forward'] for s in all_stats]) * 100
        print(f'mean over {len(all_stats)} samples: coverage {cov.mean():.2f} '
              f'% (min {cov.min():.2f}, max {cov.max():.2f}), forward '
              f'{fwd.mean():.1f} %')


if __name__ == '__main__':
    main()
