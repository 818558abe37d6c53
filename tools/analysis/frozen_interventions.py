"""Frozen-predictor controls of a pretrained PAVER model (docs/method.md,
section 9).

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
correlated). The work is done by
:func:`projects.paver.analysis.frozen_interventions
.run_frozen_interventions`.
"""
import argparse
from typing import Optional, Sequence

from mmengine.config import DictAction
from mmengine.logging import print_log

from projects.paver.analysis.frozen_interventions import \
    run_frozen_interventions
from projects.paver.analysis.frozen_model import write_json
from projects.paver.analysis.interventions import INTERVENTIONS
from projects.paver.engine.runner_setup import import_registries, load_config


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description='Frozen-predictor controls of a pretrained PAVER model')
    parser.add_argument('config', help='config file')
    parser.add_argument(
        'checkpoint', help="pretraining checkpoint, or 'random'")
    parser.add_argument(
        '--split', default='val', choices=('train', 'val', 'test'))
    parser.add_argument(
        '--interventions',
        nargs='+',
        default=INTERVENTIONS,
        choices=INTERVENTIONS,
        help='rows to evaluate; correct input is always first')
    parser.add_argument(
        '--num-bootstrap',
        type=int,
        default=1000,
        help='bootstrap resamples B')
    parser.add_argument(
        '--alpha', type=float, default=0.05, help='1 - interval confidence')
    parser.add_argument(
        '--bootstrap-unit', choices=('scene', 'sample'), default='scene')
    parser.add_argument(
        '--seed',
        type=int,
        default=0,
        help='seed of the permutations, orders and bootstrap')
    parser.add_argument('--batch-size', type=int, default=1)
    parser.add_argument('--num-workers', type=int, default=0)
    parser.add_argument(
        '--max-samples',
        type=int,
        default=None,
        help='evaluate only the first N samples of the split')
    parser.add_argument(
        '--device',
        default=None,
        help='torch device (default: cuda if available)')
    parser.add_argument('--out', help='write the summary as JSON here')
    parser.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config entries')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    cfg = import_registries(load_config(args.config, args.cfg_options))
    run = run_frozen_interventions(
        cfg,
        args.checkpoint,
        split=args.split,
        interventions=args.interventions,
        num_bootstrap=args.num_bootstrap,
        alpha=args.alpha,
        bootstrap_unit=args.bootstrap_unit,
        seed=args.seed,
        batch_size=args.batch_size,
        num_workers=args.num_workers,
        max_samples=args.max_samples,
        device=args.device)
    if args.out:
        write_json(
            args.out,
            dict(
                config=args.config,
                checkpoint=args.checkpoint,
                split=args.split,
                seed=args.seed,
                num_bootstrap=args.num_bootstrap,
                alpha=args.alpha,
                bootstrap_unit=args.bootstrap_unit,
                same_scene_donors=run['same_scene_donors'],
                results=run['results']))
        print_log(f'wrote {args.out}', logger='current')
    return run


if __name__ == '__main__':
    main()
