"""Benchmark the PAVER target step on the real nuScenes sweep, on one core.

Measures (median of many repeats after warm-up, milliseconds):

- the evidence map (numba kernel, ``build_evidence_map``: classification,
  local ground and traversal) at 100 x 100 and 200 x 200;
- a plain exact traversal of the same rays in the same run, interleaved
  with the kernel call by call: every cast ray of ``classify_returns`` traced
  in full from the sensor, cell by cell (:func:`plain_traversal`, the same
  map), and the ratio kernel / plain traversal;
- a straightforward numpy baseline of the same map in the same run: the same
  valid-return and local-ground rules in vectorised numpy, rays marked by
  sampling every half of the smaller cell side (clipped to the grid) instead
  of the exact traversal; the ratio baseline / kernel;
- the whole per-sample target step as the data pipeline runs it
  (``LidarEvidenceTransform`` + ``ActionSampler`` + ``PaverActionTargets``
  on a results dict whose points are loaded);
- the first-call JIT cost, separately: compiling into an empty numba cache
  (a fresh subprocess) and loading the on-disk cache in this process.

Usage (from the project root)::

    .venv/bin/python tools/benchmark_targets.py [--repeats 300] [--cpu 0]

The two grids are the VAD-Tiny and VAD-Base model configs' ``bev_grid``.

Goals: evidence map <= 2 ms at 100 x 100 and <= 5 ms at 200 x 200 on one
core, >= 50x the numpy baseline, and the whole kernel no slower than the plain
traversal of its rays.

Threads: ``NUMBA_NUM_THREADS=1`` and the BLAS variables are set before numpy
and numba load; the kernels are not ``parallel``, so no numba threading
layer runs (the header prints the thread count numba reports).
"""
import os

# One core, one thread: set before numpy / numba are imported.
for _var in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS',
             'NUMBA_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import glob  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os.path as osp  # noqa: E402
import pickle  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from typing import Callable, Dict, Optional, Tuple  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402
from terminaltables import GithubFlavoredMarkdownTable  # noqa: E402

import projects.paver.ops.ray_traversal as traversal  # noqa: E402
from projects.paver.ops.return_rules import ReturnRules  # noqa: E402
from projects.paver.structures import BEVGrid  # noqa: E402

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEFAULT_DATA = osp.join(ROOT, '..', 'shared', 'data', 'nuscenes_demo')
MODEL_CONFIGS = tuple(
    osp.join(ROOT, 'configs', 'paver', '_base_', 'models', f'{name}.py')
    for name in ('paver_vad-tiny', 'paver_vad-base'))


def load_sweep(data_dir: str) -> Tuple[np.ndarray, dict]:
    """The LIDAR_TOP sweep (N, 5) float32 and the info sample of a folder."""
    paths = glob.glob(osp.join(data_dir, '*LIDAR_TOP*.pcd.bin'))
    infos = glob.glob(osp.join(data_dir, '*.pkl'))
    if len(paths) != 1 or not infos:
        raise FileNotFoundError(f'{data_dir}: expected one '
                                '*LIDAR_TOP*.pcd.bin '
                                f'and an info .pkl, found {paths}, {infos}')
    with open(infos[0], 'rb') as f:
        info = pickle.load(f)['data_list'][0]
    return np.fromfile(paths[0], np.float32).reshape(-1, 5), info


# -------------------------------------------------------- plain traversal
@njit(nogil=True)
def plain_traversal(u: np.ndarray, v: np.ndarray, codes: np.ndarray, u0: float,
                    v0: float, h: int, w: int) -> np.ndarray:
    """Every cast ray traced in full from the sensor (cell units), then the
    endpoint marks: the map of ``build_evidence_map`` without its FREE-disk
    shortcut."""
    grid = np.zeros((h, w), dtype=np.uint8)  # UNKNOWN
    for i in range(u.shape[0]):
        if codes[i] != traversal.RETURN_SKIP:
            traversal.trace_segment(grid, u0, v0, u[i], v[i], 0.0, math.inf)
    traversal.mark_endpoints(grid, u, v, codes)
    return grid


# ----------------------------------------------------------- numpy baseline
def _numpy_envelope(lowest: np.ndarray, cell: float,
                    slope: float) -> np.ndarray:
    """Slope-limited lower envelope by vectorised relaxation to a fixpoint."""
    g = lowest.copy()
    a, b = slope * cell, slope * cell * np.sqrt(2.0)
    steps = [(0, 1, a), (0, -1, a), (1, 0, a), (-1, 0, a), (1, 1, b),
             (1, -1, b), (-1, 1, b), (-1, -1, b)]
    while True:
        pad = np.pad(g, 1, constant_values=np.inf)
        new = g
        for dr, dc, cost in steps:
            shifted = pad[1 + dr:1 + dr + g.shape[0],
                          1 + dc:1 + dc + g.shape[1]]
            new = np.minimum(new, shifted + cost)
        if np.array_equal(new, g):
            return g
        g = new


def numpy_evidence_map(points: np.ndarray,
                       grid: BEVGrid,
                       rules: Optional[ReturnRules] = None,
                       clip_to_grid: bool = True,
                       chunk: int = 2_000_000) -> np.ndarray:
    """Same rules as ``build_evidence_map``; rays by sampling (baseline).

    ``clip_to_grid=False`` samples every ray up to its endpoint, however far
    outside the grid (the literal baseline); True stops where the ray leaves
    the grid (a stronger baseline).
    """
    rules = ReturnRules() if rules is None else rules
    h, w = grid.bev_hw
    x_min, x_max, y_min, y_max = grid.extent
    dx, dy = (x_max - x_min) / w, (y_max - y_min) / h
    min_range, self_box = rules.min_range, rules.self_box
    obstacle_height, max_height = rules.obstacle_height, rules.max_height
    ground_cell, ground_margin = rules.ground_cell, rules.ground_margin
    ground_max_slope = rules.ground_max_slope
    p = points[:, :3].astype(np.float64)
    finite = np.isfinite(p).all(1)
    p = np.where(finite[:, None], p, 0.0)
    usable = finite & (np.hypot(p[:, 0], p[:, 1]) >= min_range)
    usable &= ~((p[:, 0] >= self_box[0]) & (p[:, 0] <= self_box[2])
                & (p[:, 1] >= self_box[1]) & (p[:, 1] <= self_box[3]))
    gx0, gy0 = x_min - ground_margin, y_min - ground_margin
    gcols = int(np.ceil((x_max - x_min + 2 * ground_margin) / ground_cell))
    grows = int(np.ceil((y_max - y_min + 2 * ground_margin) / ground_cell))
    fc = (p[:, 0] - gx0) / ground_cell
    fr = (p[:, 1] - gy0) / ground_cell
    on = usable & (fc >= 0) & (fc < gcols) & (fr >= 0) & (fr < grows)
    lowest = np.full(grows * gcols, np.inf)
    np.minimum.at(lowest, fr[on].astype(int) * gcols + fc[on].astype(int),
                  p[on, 2])
    ground = _numpy_envelope(
        lowest.reshape(grows, gcols), ground_cell, ground_max_slope)
    gi = (np.clip(fr, 0,
                  grows - 1).astype(int), np.clip(fc, 0,
                                                  gcols - 1).astype(int))
    height = p[:, 2] - ground[gi]
    cast = usable & (height <= max_height)
    obstacle = cast & (height > obstacle_height)
    q = p[cast]
    grid = np.zeros((h, w), np.uint8)
    # Sample each ray every half of the smaller cell side up to where it
    # leaves the grid (or its endpoint).
    step = 0.5 * min(dx, dy)
    length = np.hypot(q[:, 0], q[:, 1])
    with np.errstate(divide='ignore', invalid='ignore'):
        tx = np.where(q[:, 0] > 0, x_max / q[:, 0],
                      np.where(q[:, 0] < 0, x_min / q[:, 0], np.inf))
        ty = np.where(q[:, 1] > 0, y_max / q[:, 1],
                      np.where(q[:, 1] < 0, y_min / q[:, 1], np.inf))
    t_end = np.minimum(1.0, np.minimum(tx, ty)) if clip_to_grid else 1.0
    n = np.ceil(length * t_end / step).astype(np.int64)
    num_chunks = int(n.sum() // chunk) + 1  # bounds the sample arrays
    for rays in np.array_split(np.arange(len(q)), num_chunks):
        cnt = n[rays]
        ray = np.repeat(rays, cnt)
        first = np.cumsum(cnt) - cnt  # index of each ray's first sample
        k = np.arange(cnt.sum()) - np.repeat(first, cnt)
        t = k * step / np.maximum(length[ray], 1e-12)
        c = np.floor((q[ray, 0] * t - x_min) / dx).astype(np.int64)
        r = np.floor((q[ray, 1] * t - y_min) / dy).astype(np.int64)
        ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        grid[r[ok], c[ok]] = 1
    for sel, value in ((cast & ~obstacle, 1), (obstacle, 2)):
        c = np.floor((p[sel, 0] - x_min) / dx).astype(np.int64)
        r = np.floor((p[sel, 1] - y_min) / dy).astype(np.int64)
        ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        grid[r[ok], c[ok]] = value
    return grid


# ------------------------------------------------------------------- timing
def _summary(wall: list, cpu: list) -> Dict[str, float]:
    wall_ms, cpu_ms = np.array(wall) * 1e3, np.array(cpu) * 1e3
    return dict(
        median=float(np.median(wall_ms)),
        p10=float(np.percentile(wall_ms, 10)),
        p90=float(np.percentile(wall_ms, 90)),
        cpu=float(np.median(cpu_ms)),
        n=len(wall))


def paired_median_ms(fns: Tuple[Callable[[], object], ...], repeats: int,
                     warmup: int) -> Tuple[Dict[str, float], ...]:
    """:func:`median_ms` of several calls, interleaved call by call, so a
    change in the machine's load shifts all of them alike."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    wall = [[] for _ in fns]
    cpu = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    return tuple(_summary(w, c) for w, c in zip(wall, cpu))


def median_ms(fn: Callable[[], object], repeats: int,
              warmup: int) -> Dict[str, float]:
    """Wall-clock and thread-CPU milliseconds of ``fn`` (median, p10, p90).

    The CPU time of this thread is what one core spends on the call; on a
    machine shared with other jobs the wall time also holds waits for the
    core, so both are reported.
    """
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return _summary(wall, cpu)


_COLD = r'''
import json, time
import numpy as np
t0 = time.perf_counter()
from projects.paver.ops.evidence_map import build_evidence_map
t1 = time.perf_counter()
pts = np.fromfile({path!r}, np.float32).reshape(-1, 5)
build_evidence_map(pts, {grid!r})
t2 = time.perf_counter()
build_evidence_map(pts, {grid!r})
t3 = time.perf_counter()
print(json.dumps(dict(import_s=t1 - t0, first_s=t2 - t1, second_s=t3 - t2)))
'''


def cold_jit_cost(sweep_path: str,
                  grid: BEVGrid,
                  cache_dir: str = None) -> dict:
    """First-call cost in a fresh interpreter (empty cache unless given)."""
    env = dict(os.environ)
    tmp = None
    if cache_dir is None:
        tmp = tempfile.mkdtemp(prefix='paver_numba_cache_')
        cache_dir = tmp
    env['NUMBA_CACHE_DIR'] = cache_dir
    code = _COLD.format(path=sweep_path, grid=grid.to_dict())
    # The child imports the installed package (cwd: the project root).
    out = subprocess.run([sys.executable, '-c', code],
                         env=env,
                         check=True,
                         capture_output=True,
                         text=True,
                         cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fmt(d: Dict[str, float]) -> str:
    return (f"{d['median']:.2f} [{d['p10']:.2f}, {d['p90']:.2f}] / "
            f"{d['cpu']:.2f}")


def _fraction(a: Dict[str, float], b: Dict[str, float]) -> str:
    return (f"{a['median'] / b['median']:.2f} / "
            f"{a['cpu'] / b['cpu']:.2f}")


def _ratio(base: Dict[str, float], kernel: Dict[str, float]) -> str:
    return (f"{base['median'] / kernel['median']:.0f}x / "
            f"{base['cpu'] / kernel['cpu']:.0f}x")


def results_table(rows: list) -> str:
    """The results as a GitHub Markdown table, one column per grid.

    Args:
        rows (list[tuple]): Per grid ``(bev_hw, kernel, baseline, agree,
            target_step, full_ray_baseline, plain_traversal)``; timings are
            :func:`median_ms` dicts, ``agree`` a share in [0, 1].
    """
    table = [
        ['step'] + [f'{r[0][0]} x {r[0][1]}' for r in rows] + ['goal'],
        ['evidence map, numba kernel (classification + ground + traversal)'] +
        [_fmt(r[1]) for r in rows] + ['<= 2 / <= 5 ms'],
        ['plain exact traversal of the same rays (every ray in full)'] +
        [_fmt(r[6]) for r in rows] + [''],
        ['ratio kernel / plain traversal (wall / CPU medians, same run)'] +
        [_fraction(r[1], r[6]) for r in rows] + ['<= 1'],
        ['numpy sampling baseline, rays clipped to the grid'] +
        [_fmt(r[2]) for r in rows] + [''],
        ['ratio clipped baseline / kernel (wall / CPU medians)'] +
        [_ratio(r[2], r[1]) for r in rows] + ['>= 50x'],
        ['numpy sampling baseline, full rays to every endpoint'] +
        [_fmt(r[5]) for r in rows] + [''],
        ['ratio full-ray baseline / kernel (wall / CPU medians)'] +
        [_ratio(r[5], r[1]) for r in rows] + ['>= 50x'],
        ['cells where the clipped baseline equals the exact map'] +
        [f'{100 * r[3]:.2f} %' for r in rows] + [''],
        ['whole target step (evidence + ActionSampler + PaverActionTargets)'] +
        [_fmt(r[4]) for r in rows] + [''],
    ]
    return GithubFlavoredMarkdownTable(table).table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--data-dir', default=DEFAULT_DATA)
    parser.add_argument('--repeats', type=int, default=300)
    parser.add_argument('--baseline-repeats', type=int, default=15)
    parser.add_argument('--warmup', type=int, default=5)
    parser.add_argument(
        '--speed',
        type=float,
        default=7.5,
        help='ego speed for the ActionSampler, m/s')
    parser.add_argument(
        '--cpu',
        type=int,
        default=None,
        help='pin the process to this core (default: not '
        'pinned; every step is single-threaded anyway)')
    parser.add_argument(
        '--skip-cold',
        action='store_true',
        help='do not measure the empty-cache compile')
    args = parser.parse_args()

    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    where = 'not pinned' if args.cpu is None else f'pinned to cpu {args.cpu}'

    sweep, info = load_sweep(args.data_dir)
    sweep_path = glob.glob(osp.join(args.data_dir, '*LIDAR_TOP*.pcd.bin'))[0]

    from projects.paver.engine.runner_setup import load_config
    grids = [BEVGrid.from_config(load_config(p)) for p in MODEL_CONFIGS]
    cold = None if args.skip_cold else cold_jit_cost(sweep_path, grids[0])
    t0 = time.perf_counter()
    from projects.paver.ops.evidence_map import build_evidence_map
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    build_evidence_map(sweep, grids[0])
    t_first = time.perf_counter() - t0

    import torch

    import projects.paver.datasets  # noqa: F401  (registers the transforms)
    from mmdet3d.structures.points import LiDARPoints
    from projects.paver.datasets.transforms import (ActionSampler,
                                                    LidarEvidenceTransform,
                                                    PaverActionTargets)
    points = LiDARPoints(torch.from_numpy(sweep), points_dim=5)

    from projects.paver.ops.evidence_map import classify_returns
    rows = []
    for grid in grids:
        u, v, codes, _ = classify_returns(sweep, grid)
        (u0, ), (v0, ) = grid.to_cell_units(np.zeros(1), np.zeros(1))
        kernel, plain = paired_median_ms(
            (lambda: build_evidence_map(sweep, grid), lambda: plain_traversal(
                u, v, codes, float(u0), float(v0), grid.h, grid.w)),
            args.repeats, args.warmup)
        if not np.array_equal(
                build_evidence_map(sweep, grid),
                plain_traversal(u, v, codes, float(u0), float(v0), grid.h,
                                grid.w)):
            raise AssertionError('kernel and plain traversal differ')
        base = median_ms(lambda: numpy_evidence_map(sweep, grid),
                         args.baseline_repeats, 1)
        full = median_ms(
            lambda: numpy_evidence_map(sweep, grid, clip_to_grid=False),
            args.baseline_repeats, 1)
        exact = build_evidence_map(sweep, grid)
        agree = float((numpy_evidence_map(sweep, grid) == exact).mean())
        steps = [
            LidarEvidenceTransform(bev_grid=grid),
            ActionSampler(),
            PaverActionTargets(bev_grid=grid)
        ]

        def target_step():
            results = dict(
                points=points,
                token=info['token'],
                ego_speed=args.speed,
                lidar2ego=np.array(info['lidar_points']['lidar2ego']))
            for t in steps:
                results = t(results)
            return results

        step = median_ms(target_step, args.repeats, args.warmup)
        rows.append((grid.bev_hw, kernel, base, agree, step, full, plain))

    import numba
    print(f'# PAVER target benchmark: {len(sweep)} points, single thread '
          f'({where}), numba threads {numba.get_num_threads()} (kernels '
          f'not parallel: no threading layer), load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores')
    print(f'# {args.repeats} repeats (baseline {args.baseline_repeats}) after '
          f'{args.warmup} warm-up calls; milliseconds: wall median [p10, '
          f'p90] / thread-CPU median')
    print(results_table(rows))
    print(f'# first call in this process (numba cache on disk): '
          f'{1e3 * t_first:.1f} ms (import {1e3 * t_import:.0f} ms)')
    if cold is not None:
        print(f"# first call with an empty numba cache (fresh process, JIT "
              f"compile): {cold['first_s']:.2f} s; second call "
              f"{1e3 * cold['second_s']:.2f} ms")


if __name__ == '__main__':
    main()
