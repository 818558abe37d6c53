"""Train a config uninterrupted, then again resumed from that run's
``iter_<N>.pth`` in a new work dir, in the same processes (the Runner
re-seeds at construction, as a new process would start).

    python -m torch.distributed.run --nproc_per_node 2 \
        tests/test_tools/_resume_driver.py CONFIG REF_DIR RESUMED_DIR N \
        --launcher pytorch [--cfg-options ...]
"""
import argparse
import os.path as osp

from mmengine.config import DictAction
from mmengine.runner import Runner

from projects.paver.engine.runner_setup import load_cfg


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('config')
    parser.add_argument('ref_dir')
    parser.add_argument('resumed_dir')
    parser.add_argument('resume_iter', type=int)
    parser.add_argument('--launcher', default='none')
    parser.add_argument('--cfg-options', nargs='+', action=DictAction)
    args = parser.parse_args()
    for work_dir, resume_from in (
        (args.ref_dir, None),
        (args.resumed_dir,
         osp.join(args.ref_dir, f'iter_{args.resume_iter}.pth')),
    ):
        cfg = load_cfg(args.config, work_dir, args.cfg_options, args.launcher)
        # mmengine keeps one logger / message hub / visualizer per name.
        name = osp.basename(work_dir)
        cfg.experiment_name = name
        cfg.visualizer.name = f'visualizer_{name}'
        if resume_from is not None:
            cfg.resume, cfg.load_from = True, resume_from
        Runner.from_cfg(cfg).train()


if __name__ == '__main__':
    main()
