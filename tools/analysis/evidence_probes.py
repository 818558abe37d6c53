"""Frozen linear probes of Unknown / Free / Occupied from BEV features, by
region, for two checkpoints side by side (SPEC section 8).

    python tools/analysis/evidence_probes.py CONFIG CKPT_A CKPT_B
        [--names before after] [--split val] [--ring-radius 3]
        [--max-cells 400] [--test-fraction 0.3] [--C 1.0] [--max-iter 500]
        [--seed 0] [--batch-size 1] [--num-workers 0] [--max-samples N]
        [--device cpu|cuda] [--out probes.json] [--cfg-options k=v ...]

A checkpoint may be ``random``: the config's own initialisation (seeded
``init_weights``), the "before pretraining" reference: an ImageNet backbone
under the nuScenes configs (their ``init_cfg``), scratch under the demo one.

Per sample, the BEV cells are split into the action corridor (the corridor
mask), the adjacent ring (within ``--ring-radius`` cells of it) and the rest;
up to ``--max-cells`` cells per region are drawn (the same cells for both
checkpoints). Per region and checkpoint a multinomial logistic regression on
standardised features is fitted on training scenes and scored by macro
one-vs-rest ROC-AUC on held-out scenes (held-out samples if the split has one
scene). Labels are the LiDAR evidence map of the pipeline.
"""
import argparse
import os.path as osp
import sys
from typing import Dict

import numpy as np
import torch
from mmengine.config import DictAction
from mmengine.logging import print_log

sys.path.insert(0, osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))

from projects.paver.evaluation.frozen_runner import (  # noqa: E402
    build_frozen_model, build_split, forward_bev, iterate_batches,
    prepare_config, stack_gt, write_json)
from projects.paver.evaluation.probes import (  # noqa: E402
    CLASS_NAMES, ProbeDataset, format_probe_table, probe_regions,
    region_masks, select_cells)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('config', help='config file')
    parser.add_argument('checkpoints', nargs=2, metavar='CKPT',
                        help="two checkpoints (or 'random')")
    parser.add_argument('--names', nargs=2, default=None,
                        help='column names (default: file names)')
    parser.add_argument('--split', default='val',
                        choices=('train', 'val', 'test'))
    parser.add_argument('--ring-radius', type=float, default=3.0,
                        help='adjacent-ring width, BEV cells')
    parser.add_argument('--max-cells', type=int, default=400,
                        help='cells drawn per region and sample')
    parser.add_argument('--test-fraction', type=float, default=0.3)
    parser.add_argument('--C', dest='c_reg', type=float, default=1.0,
                        help='inverse L2 strength of the probe')
    parser.add_argument('--max-iter', type=int, default=500)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--batch-size', type=int, default=1)
    parser.add_argument('--num-workers', type=int, default=0)
    parser.add_argument('--max-samples', type=int, default=None)
    parser.add_argument('--device', default=None)
    parser.add_argument('--out', help='write the results as JSON here')
    parser.add_argument('--cfg-options', nargs='+', action=DictAction)
    args = parser.parse_args()
    if args.names is None:
        args.names = [osp.splitext(osp.basename(c))[0] for c in args.checkpoints]
        if args.names[0] == args.names[1]:
            args.names = [f'A:{args.names[0]}', f'B:{args.names[1]}']
    return args


def main() -> None:
    args = parse_args()
    device = args.device or ('cuda' if torch.cuda.is_available() else 'cpu')
    cfg = prepare_config(args.config, args.cfg_options)
    dataset = build_split(cfg, args.split)
    models = [build_frozen_model(cfg, ckpt, device, seed=args.seed)
              for ckpt in args.checkpoints]
    num = len(dataset) if args.max_samples is None else min(
        len(dataset), args.max_samples)
    data = {name: ProbeDataset() for name in args.names}
    for indices, batch in iterate_batches(dataset, range(num), args.batch_size,
                                          args.num_workers):
        # Both models see the same preprocessed batch.
        bevs = []
        samples = None
        for model in models:
            bev, samples = forward_bev(model, batch)
            bevs.append(bev.float().cpu().numpy())
        gt = stack_gt(samples, torch.device('cpu'),
                      keys=('corridor_mask', 'evidence_map'))
        for b, idx in enumerate(indices):
            regions = region_masks(gt['corridor_mask'][b].numpy(),
                                   args.ring_radius)
            # Cell choice depends on the sample only, not on the model.
            rng = np.random.default_rng([args.seed, idx])
            cells = select_cells(regions, args.max_cells, rng)
            scene = str(samples[b].metainfo.get('scene_token', ''))
            evidence = gt['evidence_map'][b].numpy()
            for name, bev in zip(args.names, bevs):
                data[name].add(bev[b], evidence, cells, sample_id=idx,
                               scene=scene)
    results = {
        name: probe_regions(data[name], test_fraction=args.test_fraction,
                            seed=args.seed, c_reg=args.c_reg,
                            max_iter=args.max_iter)
        for name in args.names
    }
    lines = [format_probe_table(results, ring_radius=args.ring_radius)]
    lines.append('per-class ROC-AUC (' + ', '.join(
        CLASS_NAMES.values()) + '):')
    for name in args.names:
        for region, res in results[name].items():
            per = ', '.join(f'{res["per_class"][c]:.4f}' for c in CLASS_NAMES)
            lines.append(f'  {name:<20} {region:<9} {per}   (train '
                         f'{res["num_train"]}, test {res["num_test"]} cells)')
    lines.append(f'checkpoints: {args.checkpoints}; split: {args.split}; '
                 f'{num} samples')
    print_log('\n'.join(lines), logger='current')
    if args.out:
        payload: Dict[str, object] = dict(
            config=args.config, checkpoints=args.checkpoints, names=args.names,
            split=args.split, ring_radius=args.ring_radius,
            max_cells=args.max_cells, seed=args.seed, results=results)
        write_json(args.out, payload)
        print_log(f'wrote {args.out}', logger='current')


if __name__ == '__main__':
    main()
