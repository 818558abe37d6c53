"""Time one PAVER pretraining iteration at VAD-Tiny's real input size.

Measures forward + backward seconds per iteration of the whole model, the
part of it spent in the PAVER head (the head's forward + loss + backward on
detached BEV features, timed on its own), the optimizer step and the peak
memory, then prints a table and the ratio lines.

CPU (goal: head share <= 1 %)::

    python tools/benchmark_step.py --iters 2

GPU (goal: <= 0.25 s/iter at 4 samples with AMP on one H100)::

    python tools/benchmark_step.py --device cuda --batch 4 --amp --iters 20

Inputs are synthetic (random normalised images, random action targets) with
the real nuScenes calibration of the demo frame when it is found (else a
synthetic six-camera rig), so the cross-attention sees realistic camera
coverage.
"""
import argparse
import os
import os.path as osp
import pickle
import resource
import time
from typing import List

import numpy as np
import torch

from projects.paver.structures import VAD_CAMERA_ORDER

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEMO_INFO = osp.join(ROOT, '..', 'shared', 'data', 'nuscenes_demo',
                     'n015-2018-07-24-11-22-45+0800.pkl')


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument(
        '--config',
        default=osp.join(ROOT, 'configs', 'paver', '_base_', 'models',
                         'paver_vad-tiny.py'),
        help='config whose `model` is built (default: VAD-Tiny model)')
    p.add_argument('--device', default='cpu', choices=('cpu', 'cuda'))
    p.add_argument('--batch', type=int, default=1, help='samples per iter')
    p.add_argument('--iters', type=int, default=3, help='timed iterations')
    p.add_argument('--warmup', type=int, default=1, help='untimed iters')
    p.add_argument(
        '--amp',
        action='store_true',
        help='fp16 autocast + GradScaler (CUDA only)')
    p.add_argument(
        '--img-hw',
        type=int,
        nargs=2,
        default=(384, 640),
        help='padded network input size (VAD-Tiny: 384 640)')
    p.add_argument(
        '--scale',
        type=float,
        default=0.4,
        help='image scale of the calibration (VAD-Tiny: 0.4)')
    p.add_argument('--num-slots', type=int, default=12, help='S')
    p.add_argument('--num-steps', type=int, default=6, help='T')
    p.add_argument(
        '--info',
        default=os.environ.get('PAVER_NUSCENES_INFO', DEMO_INFO),
        help='mmdet3d info .pkl for the camera calibration')
    p.add_argument(
        '--threads',
        type=int,
        default=0,
        help='torch CPU threads (0: leave torch default)')
    return p.parse_args()


def lidar2img_from_info(path: str, scale: float) -> np.ndarray:
    """(6, 4, 4) ``diag(s, s, 1, 1) @ cam2img @ lidar2cam`` of the first
    sample of an mmdet3d v1.1 info file, VAD's camera order."""
    with open(path, 'rb') as f:
        info = pickle.load(f)['data_list'][0]
    mats = []
    for cam in VAD_CAMERA_ORDER:
        k = np.eye(4)
        k[:3, :3] = np.asarray(info['images'][cam]['cam2img'])
        mats.append(
            np.diag([scale, scale, 1, 1]) @ k @ np.asarray(
                info['images'][cam]['lidar2cam']))
    return np.stack(mats)


def synthetic_lidar2img(img_hw) -> np.ndarray:
    """Six pinhole cameras (70 deg FOV) 1.5 m above the LiDAR origin."""
    h, w = img_hw
    f = (w / 2) / np.tan(np.deg2rad(35.))
    k = np.array([[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0],
                  [0, 0, 0, 1]])
    mats = []
    for yaw in np.deg2rad((90., 35., 145., 270., 215., 325.)):
        rot = np.stack([[np.sin(yaw), -np.cos(yaw), 0.], [0., 0., -1.],
                        [np.cos(yaw), np.sin(yaw), 0.]])
        l2c = np.eye(4)
        l2c[:3, :3] = rot
        l2c[:3, 3] = -rot @ np.array([0., 0., 1.5])
        mats.append(k @ l2c)
    return np.stack(mats)


def make_batch(args, device, bev_hw, generator):
    from mmengine.structures import BaseDataElement

    from mmdet3d.structures import Det3DDataSample
    if osp.isfile(args.info):
        l2i, calib = lidar2img_from_info(args.info, args.scale), 'nuScenes'
    else:
        l2i, calib = synthetic_lidar2img(args.img_hw), 'synthetic'
    s, t = args.num_slots, args.num_steps
    samples: List = []
    for _ in range(args.batch):
        ds = Det3DDataSample(
            metainfo=dict(
                lidar2img=list(l2i),
                img_shape=[tuple(args.img_hw)] * 6,
                can_bus=np.zeros(18)))
        centers = torch.rand(
            s, t, 2, generator=generator) * torch.tensor(
                [6., 25.]) + torch.tensor([-3., 0.])  # ahead of the car
        ds.gt_paver = BaseDataElement(
            action_states=torch.randn(s, t, 4, generator=generator),
            action_centers=centers,
            risk_target=torch.rand(s, t, generator=generator),
            unknown_target=torch.rand(s, t, generator=generator),
            target_valid=torch.ones(s, t, dtype=torch.bool),
            corridor_mask=torch.rand(*bev_hw, generator=generator) < 0.03)
        samples.append(ds.to(device))
    imgs = torch.randn(
        args.batch,
        6,
        3,
        *args.img_hw,
        generator=generator,
    ) * 50.
    return dict(imgs=imgs.to(device)), samples, calib


def sync(device: str) -> None:
    if device == 'cuda':
        torch.cuda.synchronize()


def main() -> None:
    args = parse_args()
    if args.amp and args.device != 'cuda':
        raise SystemExit('--amp needs --device cuda')
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from mmengine import Config

    from mmdet3d.registry import MODELS
    from mmdet3d.utils import register_all_modules
    register_all_modules(init_default_scope=True)
    import projects.paver.models  # noqa: F401  (registers PAVER's modules)
    from projects.paver.structures.paver_targets import (HEAD_FIELDS,
                                                         stack_targets)

    device = args.device
    if device == 'cuda':
        torch.backends.cudnn.benchmark = True
    torch.manual_seed(0)
    cfg = Config.fromfile(args.config)
    model = MODELS.build(cfg.model).to(device).train()
    head = model.paver_head
    bev_hw = model.bev_grid.bev_hw
    gen = torch.Generator().manual_seed(0)
    inputs, samples, calib = make_batch(args, device, bev_hw, gen)
    params = [p for p in model.parameters() if p.requires_grad]
    optim = torch.optim.AdamW(params, lr=5e-5, weight_decay=0.01)
    scaler = torch.amp.GradScaler('cuda', enabled=args.amp)

    def autocast():
        return torch.autocast(
            device_type=device, dtype=torch.float16, enabled=args.amp)

    fwd_bwd, opt_step = [], []
    if device == 'cuda':
        torch.cuda.reset_peak_memory_stats()
    for it in range(args.warmup + args.iters):
        optim.zero_grad(set_to_none=True)
        sync(device)
        t0 = time.perf_counter()
        with autocast():
            losses = model.loss(inputs, samples)
        scaler.scale(sum(losses.values())).backward()
        sync(device)
        t1 = time.perf_counter()
        scaler.step(optim)
        scaler.update()
        sync(device)
        t2 = time.perf_counter()
        if it >= args.warmup:
            fwd_bwd.append(t1 - t0)
            opt_step.append(t2 - t1)
        print(
            f'iter {it}{" (warm-up)" if it < args.warmup else ""}: '
            f'fwd+bwd {t1 - t0:.3f} s, optimizer {t2 - t1:.3f} s, ' +
            ', '.join(f'{k} {v.item():.4f}' for k, v in losses.items()),
            flush=True)

    # The PAVER head alone, on detached BEV features of this batch.
    metas = [s.metainfo for s in samples]
    gt = stack_targets(samples, HEAD_FIELDS, torch.device(device))
    with torch.no_grad(), autocast():
        bev = model.extract_feat(inputs, metas)
    head_times = []
    for it in range(args.warmup + max(args.iters, 5)):
        feats = bev.detach().requires_grad_(True)
        head.zero_grad(set_to_none=True)
        sync(device)
        t0 = time.perf_counter()
        with autocast():
            r, u = head(feats, gt['action_centers'], gt['action_states'],
                        gt['corridor_mask'])
            hl = head.loss(r, u, gt['risk_target'], gt['unknown_target'],
                           gt['target_valid'])
        scaler.scale(sum(hl.values())).backward()
        sync(device)
        if it >= args.warmup:
            head_times.append(time.perf_counter() - t0)

    if device == 'cuda':
        peak = torch.cuda.max_memory_allocated() / 2**30
        peak_what = 'torch.cuda.max_memory_allocated'
        dev_name = torch.cuda.get_device_name()
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        peak_what = 'process max RSS'
        dev_name = f'CPU, {torch.get_num_threads()} threads'
    total = float(np.mean(fwd_bwd))
    head_t = float(np.mean(head_times))
    step = total + float(np.mean(opt_step))
    rows = [
        ('config', osp.relpath(args.config, ROOT)),
        ('device', dev_name),
        ('batch x views x image', f'{args.batch} x 6 x 3 x '
         f'{args.img_hw[0]} x {args.img_hw[1]}'),
        ('BEV grid / S x T', f'{bev_hw[0]} x {bev_hw[1]} / '
         f'{args.num_slots} x {args.num_steps}'),
        ('calibration', calib),
        ('AMP (fp16)', str(args.amp)),
        ('timed iterations', f'{len(fwd_bwd)} (+{args.warmup} warm-up)'),
        ('fwd+bwd s/iter (mean)', f'{total:.4f}'),
        ('fwd+bwd s/iter (min / max)',
         f'{min(fwd_bwd):.4f} / {max(fwd_bwd):.4f}'),
        ('optimizer step s/iter', f'{np.mean(opt_step):.4f}'),
        ('train iter s/iter (fwd+bwd+step)', f'{step:.4f}'),
        ('PAVER head fwd+bwd s/iter', f'{head_t:.6f}'),
        (f'peak memory ({peak_what})', f'{peak:.2f} GiB'),
    ]
    width = max(len(k) for k, _ in rows)
    print('\n' + '-' * (width + 40))
    for k, v in rows:
        print(f'{k:<{width}} | {v}')
    print('-' * (width + 40))
    print(f'ratio: PAVER head / fwd+bwd = {head_t / total * 100:.3f} % '
          '(goal <= 1 %)')
    if device == 'cuda':
        print(f'ratio: train iter / 0.25 s goal = {step / 0.25:.2f} '
              f'(at batch {args.batch}; paper: ~0.30 s/iter, 4 x 4 samples '
              'on RTX 5090s)')


if __name__ == '__main__':
    main()
