"""Frozen-predictor controls of a pretrained PAVER model (SPEC section 8).

    python tools/analysis/frozen_interventions.py CONFIG CKPT [--split val]
        [--num-bootstrap 1000] [--seed 0] [--batch-size 1] [--num-workers 0]
        [--max-samples N] [--device cpu|cuda] [--out results.json]
        [--cfg-options key=value ...]

Evaluates the frozen encoder + head on a split with the correct input and
with four interventions on the head's inputs:

- cross-scene BEV: the BEV features of another sample (another scene
  whenever the split allows it; samples are processed in an order in which
  neighbours come from different scenes, and each sample takes its
  predecessor's features, so every feature map is computed once);
- zero context: all BEV features set to zero;
- spatial permutation: one fixed random permutation of the H*W BEV cells;
- action permutation: the (state, centre) entries of each sample permuted
  among its valid entries, targets kept in place.

Prints risk / unknown BCE (nats, mean over valid entries), the delta to
correct input and percentile 95 % intervals from a scene bootstrap (scenes
resampled with replacement, paired across rows). With a single scene the
scene intervals collapse to the point; ``--bootstrap-unit sample`` then
resamples samples instead (narrower than the truth: samples of a scene are
correlated).
"""
import argparse
import os.path as osp
import sys
from typing import Dict

import torch
from mmengine.config import DictAction
from mmengine.logging import print_log

sys.path.insert(0, osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))

from projects.paver.evaluation.frozen_controls import (  # noqa: E402
    InterventionAccumulator, format_table, run_controls)
from projects.paver.evaluation.frozen_runner import (  # noqa: E402
    build_frozen_model, build_split, forward_bev, iterate_batches,
    prepare_config, scene_tokens_of, stack_gt, write_json)
from projects.paver.evaluation.interventions import (  # noqa: E402
    INTERVENTIONS, cross_scene_donors, cross_scene_order,
    make_cell_permutation)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('config', help='config file')
    parser.add_argument('checkpoint',
                        help="pretraining checkpoint, or 'random'")
    parser.add_argument('--split', default='val',
                        choices=('train', 'val', 'test'))
    parser.add_argument('--interventions', nargs='+', default=INTERVENTIONS,
                        choices=INTERVENTIONS,
                        help='rows to evaluate; correct input is always first')
    parser.add_argument('--num-bootstrap', type=int, default=1000,
                        help='bootstrap resamples B')
    parser.add_argument('--alpha', type=float, default=0.05,
                        help='1 - interval confidence')
    parser.add_argument('--bootstrap-unit', choices=('scene', 'sample'),
                        default='scene')
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the permutations, orders and bootstrap')
    parser.add_argument('--batch-size', type=int, default=1)
    parser.add_argument('--num-workers', type=int, default=0)
    parser.add_argument('--max-samples', type=int, default=None,
                        help='evaluate only the first N samples of the split')
    parser.add_argument('--device', default=None,
                        help='torch device (default: cuda if available)')
    parser.add_argument('--out', help='write the summary as JSON here')
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        help='override config entries')
    args = parser.parse_args()
    names = ['correct'] + [n for n in args.interventions if n != 'correct']
    args.interventions = tuple(dict.fromkeys(names))
    return args


def main() -> None:
    args = parse_args()
    device = args.device or ('cuda' if torch.cuda.is_available() else 'cpu')
    cfg = prepare_config(args.config, args.cfg_options)
    dataset = build_split(cfg, args.split)
    model = build_frozen_model(cfg, args.checkpoint, device, seed=args.seed,
                               require_prefixes=('paver_head.', ))
    scenes_all = scene_tokens_of(dataset)
    num = len(dataset) if args.max_samples is None else min(
        len(dataset), args.max_samples)
    scenes_all = scenes_all[:num]
    order = cross_scene_order(scenes_all, seed=args.seed)
    donors = cross_scene_donors(order)
    same_scene = int(sum(scenes_all[i] == scenes_all[donors[i]]
                         for i in range(num)))
    bev_h, bev_w = model.pts_bbox_head.bev_h, model.pts_bbox_head.bev_w
    cell_perm = make_cell_permutation(bev_h, bev_w, seed=args.seed)
    acc = InterventionAccumulator(args.interventions)
    print_log(f'{num} samples of {len(set(scenes_all))} scenes on {device}; '
              f'cross-scene donors from the same scene: {same_scene}',
              logger='current')

    def batches():
        for indices, batch in iterate_batches(
                dataset, order[:num].tolist(), args.batch_size,
                args.num_workers):
            bev, samples = forward_bev(model, batch)
            gt = stack_gt(samples, bev.device)
            tokens = [str(s.metainfo.get('token', i))
                      for s, i in zip(samples, indices)]
            groups = [str(s.metainfo.get('scene_token', ''))
                      if args.bootstrap_unit == 'scene' else t
                      for s, t in zip(samples, tokens)]
            yield bev, gt, groups, tokens, indices

    run_controls(batches(), model.paver_head, acc, cell_perm, seed=args.seed)
    summary = acc.summarize(num_bootstrap=args.num_bootstrap, seed=args.seed,
                            alpha=args.alpha)
    table = format_table(summary, alpha=args.alpha,
                         num_bootstrap=args.num_bootstrap,
                         unit=args.bootstrap_unit)
    notes = [f'checkpoint: {args.checkpoint}; split: {args.split}; BEV '
             f'{bev_h} x {bev_w}']
    if 'cross_scene' in args.interventions:
        notes.append(f'cross-scene donors sharing the recipient\'s scene: '
                     f'{same_scene} of {num}')
    print_log('\n'.join([table] + notes), logger='current')
    if args.out:
        payload: Dict[str, object] = dict(
            config=args.config, checkpoint=args.checkpoint, split=args.split,
            seed=args.seed, num_bootstrap=args.num_bootstrap,
            alpha=args.alpha, bootstrap_unit=args.bootstrap_unit,
            same_scene_donors=same_scene, results=summary)
        write_json(args.out, payload)
        print_log(f'wrote {args.out}', logger='current')


if __name__ == '__main__':
    main()
