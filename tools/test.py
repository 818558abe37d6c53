"""Evaluate a PAVER checkpoint with the configured metric (mmdet3d flags).

    python tools/test.py CONFIG CHECKPOINT [--work-dir DIR]
        [--cfg-options key=value ...] [--launcher none|pytorch|slurm|mpi]

Multi-GPU / multi-node: ``tools/dist_test.sh CONFIG CHECKPOINT GPUS``.
"""
import argparse
import os
import os.path as osp
from typing import Optional, Sequence

from mmengine.config import DictAction
from mmengine.registry import RUNNERS
from mmengine.runner import Runner

from projects.paver.engine.runner_setup import load_cfg
from projects.paver.transfer import (CheckpointMismatchError,
                                     check_checkpoint_fits)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description='PAVER evaluation')
    parser.add_argument('config', help='config file')
    parser.add_argument('checkpoint', help='checkpoint file')
    parser.add_argument('--work-dir', help='folder for the evaluation log')
    parser.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config entries, e.g. test_dataloader.batch_size=1')
    parser.add_argument(
        '--launcher',
        choices=['none', 'pytorch', 'slurm', 'mpi'],
        default='none',
        help='job launcher')
    parser.add_argument('--local_rank', '--local-rank', type=int, default=0)
    args = parser.parse_args(argv)
    os.environ.setdefault('LOCAL_RANK', str(args.local_rank))
    return args


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = parse_args(argv)
    for what, path in (('config', args.config), ('checkpoint',
                                                 args.checkpoint)):
        if not osp.isfile(path):
            raise FileNotFoundError(f'{what} not found: {path}')
    cfg = load_cfg(args.config, args.work_dir, args.cfg_options, args.launcher)
    cfg.load_from = args.checkpoint
    runner = (
        Runner.from_cfg(cfg)
        if 'runner_type' not in cfg else RUNNERS.build(cfg))
    # The Runner loads load_from non-strictly: check first that the file is
    # exactly this model, so no tensor is evaluated at its random init.
    try:
        check_checkpoint_fits(runner.model, args.checkpoint, args.config)
    except CheckpointMismatchError as err:
        raise SystemExit(f'tools/test.py: {err}') from None
    runner.test()


if __name__ == '__main__':
    main()
