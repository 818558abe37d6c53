"""Audit PAVER's action targets over a dataset split, without a model.

    python tools/analysis/audit_targets.py CONFIG [--split train|val|test]
        [--max-samples N] [--out DIR] [--keep-images] [--seed S]
        [--cfg-options key=value ...]

Runs the split's dataset pipeline sample by sample (image loading, resizing
and packing steps are dropped: the targets do not read pixels, and the audit
needs the raw result keys) and reports target coverage (% of BEV cells in the
corridor, forward share = corridor cells ahead of the ego, ego-frame x > 0),
risk/unknown histograms, the invalid-entry rate, the evidence-map mix, the
speed sources and the time per sample and per step. Prints a table and writes
``target_histograms.png``, ``coverage_heatmap.png`` and ``audit_summary.json``
into ``--out`` (default ``work_dirs/audit_targets/<config name>``).

Run it before pretraining: a coverage far from the paper's ~2.66 % of cells, a
forward share below ~100 %, many invalid entries or mostly ``default`` speeds
mean the targets are not what the method expects.
"""
import argparse
import json
import os
import os.path as osp
import random
import sys
import time
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np
from mmengine.config import Config, ConfigDict, DictAction

sys.path.insert(0, osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))

#: Substrings of pipeline step types dropped by default: image loading,
#: photometric / geometric image steps and the packer (the audit needs the
#: unpacked result keys). The target steps never read pixels.
DEFAULT_SKIP_PATTERNS = ('Image', 'Img', 'ScalePad', 'Pack')

SPLIT_LOADERS = dict(train='train_dataloader', val='val_dataloader',
                     test='test_dataloader')


def _type_name(step) -> str:
    kind = step.get('type') if isinstance(step, dict) else type(step)
    return kind if isinstance(kind, str) else getattr(kind, '__name__', str(kind))


def split_dataset_cfg(cfg: Config, split: str) -> ConfigDict:
    """The dataset config of a split, unwrapped from dataset wrappers.

    Args:
        cfg (Config): Full config.
        split (str): ``'train'``, ``'val'`` or ``'test'``.

    Returns:
        ConfigDict: A copy of the innermost dataset config (the one holding
        ``pipeline``).
    """
    if split not in SPLIT_LOADERS:
        raise ValueError(f'split must be one of {sorted(SPLIT_LOADERS)}, got {split!r}')
    loader = cfg.get(SPLIT_LOADERS[split])
    if not loader or 'dataset' not in loader:
        raise KeyError(f'config {cfg.filename} has no {SPLIT_LOADERS[split]}.dataset')
    dataset = loader['dataset']
    # CBGSDataset / RepeatDataset / ClassBalancedDataset wrap the real one.
    while 'pipeline' not in dataset and 'dataset' in dataset:
        dataset = dataset['dataset']
    if 'pipeline' not in dataset:
        raise KeyError(f'{SPLIT_LOADERS[split]}.dataset of {cfg.filename} has no '
                       'pipeline')
    return ConfigDict(dataset.to_dict() if hasattr(dataset, 'to_dict') else dataset)


def select_steps(pipeline: Sequence, skip_patterns: Iterable[str] = DEFAULT_SKIP_PATTERNS
                 ) -> Tuple[List, List[str]]:
    """Split a pipeline into kept steps and the names of dropped ones.

    Args:
        pipeline (Sequence): Transform configs (dicts) or transform objects.
        skip_patterns (Iterable[str]): A step is dropped when its type name
            contains one of these substrings.

    Returns:
        tuple[list, list[str]]: Kept steps (as given) and dropped type names.
    """
    patterns = tuple(skip_patterns)
    kept, dropped = [], []
    for step in pipeline:
        name = _type_name(step)
        if any(p in name for p in patterns):
            dropped.append(name)
        else:
            kept.append(step)
    return kept, dropped


def run_audit(cfg: Config,
              split: str = 'train',
              max_samples: Optional[int] = None,
              skip_patterns: Iterable[str] = DEFAULT_SKIP_PATTERNS,
              seed: int = 0,
              log_every: int = 0):
    """Run the split's target pipeline and accumulate the audit.

    Args:
        cfg (Config): Full config (its ``custom_imports`` already imported,
            as :meth:`Config.fromfile` does).
        split (str): ``'train'``, ``'val'`` or ``'test'``.
        max_samples (int, optional): Audit only the first N samples.
        skip_patterns (Iterable[str]): See :func:`select_steps`; empty keeps
            every step (the packer then removes the keys the audit reads).
        seed (int): Seeds Python's and numpy's global generators, so random
            steps (action perturbation in training) repeat.
        log_every (int): Print progress every N samples (0: never).

    Returns:
        tuple[TargetAudit, list[str]]: The audit and the dropped step types.
    """
    from mmengine.registry import init_default_scope

    from mmdet3d.registry import DATASETS, TRANSFORMS
    from projects.paver.evaluation.target_audit import TargetAudit

    init_default_scope(cfg.get('default_scope', 'mmdet3d'))
    dataset_cfg = split_dataset_cfg(cfg, split)
    steps, dropped = select_steps(dataset_cfg.pop('pipeline'), skip_patterns)
    dataset_cfg['pipeline'] = []
    dataset = DATASETS.build(dataset_cfg)
    transforms = [s if callable(s) else TRANSFORMS.build(s) for s in steps]
    names = [type(t).__name__ for t in transforms]
    # The grid the corridor lives on: the target step's range, else the
    # config's, else the VAD range.
    pcr = next((s.get('point_cloud_range') for s in steps if isinstance(s, dict)
                and _type_name(s) == 'PaverActionTargets' and s.get('point_cloud_range')),
               cfg.get('point_cloud_range', (-15., -30., -2., 15., 30., 2.)))
    audit = TargetAudit(point_cloud_range=pcr)
    random.seed(seed)
    np.random.seed(seed)
    num = len(dataset) if max_samples is None else min(len(dataset), int(max_samples))
    if num == 0:
        raise ValueError(f'{split} split of {cfg.filename} has no sample to audit')
    for idx in range(num):
        step_times = {}
        start = time.perf_counter()
        results = dataset.get_data_info(idx)
        step_times['get_data_info'] = time.perf_counter() - start
        for name, transform in zip(names, transforms):
            t0 = time.perf_counter()
            results = transform(results)
            step_times[name] = step_times.get(name, 0.0) + time.perf_counter() - t0
            if results is None:
                raise RuntimeError(f'pipeline step {name} dropped sample {idx} '
                                   '(returned None); the audit needs every sample')
        audit.add(results, time_s=time.perf_counter() - start, step_times=step_times)
        if log_every and (idx + 1) % log_every == 0:
            print(f'[{idx + 1}/{num}] samples audited', flush=True)
    return audit, dropped


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description='Audit PAVER action targets')
    parser.add_argument('config', help='config file')
    parser.add_argument('--split', choices=sorted(SPLIT_LOADERS), default='train')
    parser.add_argument('--max-samples', type=int, default=None,
                        help='audit the first N samples only')
    parser.add_argument('--out', default=None, help='output folder')
    parser.add_argument('--keep-images', action='store_true',
                        help='keep image steps too (slower; the packer is still dropped)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        help='override config entries')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    if not osp.isfile(args.config):
        raise FileNotFoundError(f'config not found: {args.config}')
    cfg = Config.fromfile(args.config)
    if args.cfg_options:
        cfg.merge_from_dict(args.cfg_options)
    out = args.out or osp.join('work_dirs', 'audit_targets',
                               osp.splitext(osp.basename(args.config))[0])
    os.makedirs(out, exist_ok=True)
    skip = ('Pack', ) if args.keep_images else DEFAULT_SKIP_PATTERNS
    audit, dropped = run_audit(cfg, args.split, args.max_samples, skip,
                               seed=args.seed, log_every=100)
    title = (f'PAVER target audit: {osp.basename(args.config)}, split '
             f'{args.split}, steps dropped: {", ".join(dropped) or "none"}')
    print(audit.format_table(title))
    hist_path, heat_path = audit.save_figures(out)
    summary = audit.summary()
    summary.update(config=args.config, split=args.split, dropped_steps=dropped)
    json_path = osp.join(out, 'audit_summary.json')
    with open(json_path, 'w') as f:
        json.dump(summary, f, indent=1)
    print(f'wrote {hist_path}\nwrote {heat_path}\nwrote {json_path}')
    return summary


if __name__ == '__main__':
    main()
