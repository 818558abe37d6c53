"""Run a config's target pipeline sample by sample and audit the targets
(the library side of ``tools/analysis/audit_targets.py``).

Image loading, photometric / geometric image steps and the packer are
dropped by default: the target steps never read pixels, and the audit needs
the unpacked result keys (``corridor_mask``, ``risk_target``, ...).

The action noise of training mode comes from the ``ActionSampler`` step's
own ``seed`` (with each sample's token and epoch), not from a global
generator: :func:`run_audit`'s ``seed`` therefore sets the ``seed`` of every
step that takes one (:func:`seed_steps`).
"""
import inspect
import json
import os
import os.path as osp
import random
import time
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np
from mmengine.config import Config, ConfigDict

from ..structures import BEVGrid
from .target_audit import TargetAudit

__all__ = [
    'DEFAULT_SKIP_PATTERNS', 'SPLIT_LOADERS', 'split_dataset_cfg',
    'select_steps', 'seed_steps', 'run_audit', 'report_audit'
]

#: Substrings of pipeline step types dropped by default: image loading,
#: photometric / geometric image steps and the packer.
DEFAULT_SKIP_PATTERNS = ('Image', 'Img', 'ScalePad', 'Pack')

SPLIT_LOADERS = dict(
    train='train_dataloader', val='val_dataloader', test='test_dataloader')


def _type_name(step) -> str:
    kind = step.get('type') if isinstance(step, dict) else type(step)
    return kind if isinstance(kind, str) else getattr(kind, '__name__',
                                                      str(kind))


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
        raise ValueError(f'split must be one of {sorted(SPLIT_LOADERS)}, '
                         f'got {split!r}')
    loader = cfg.get(SPLIT_LOADERS[split])
    if not loader or 'dataset' not in loader:
        raise KeyError(f'config {cfg.filename} has no '
                       f'{SPLIT_LOADERS[split]}.dataset')
    dataset = loader['dataset']
    # CBGSDataset / RepeatDataset / ClassBalancedDataset wrap the real one.
    while 'pipeline' not in dataset and 'dataset' in dataset:
        dataset = dataset['dataset']
    if 'pipeline' not in dataset:
        raise KeyError(f'{SPLIT_LOADERS[split]}.dataset of {cfg.filename} '
                       'has no pipeline')
    return ConfigDict(
        dataset.to_dict() if hasattr(dataset, 'to_dict') else dataset)


def select_steps(
    pipeline: Sequence,
    skip_patterns: Iterable[str] = DEFAULT_SKIP_PATTERNS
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


def seed_steps(steps: Sequence, seed: int) -> Tuple[List, List[str]]:
    """Set ``seed`` in the configs of the steps whose transform takes one.

    Args:
        steps (Sequence): Transform configs (dicts, ``type`` a registered
            name or a class) or transform objects (left as they are).
        seed (int): The seed to set.

    Returns:
        tuple[list, list[str]]: The steps (changed configs are copies) and
        the type names of those given the seed.
    """
    from mmdet3d.registry import TRANSFORMS

    out, seeded = [], []
    for step in steps:
        if isinstance(step, dict):
            kind = step.get('type')
            cls = TRANSFORMS.get(kind) if isinstance(kind, str) else kind
            if cls is None:
                raise KeyError(f'pipeline step type {kind!r} is not '
                               'registered in mmdet3d.registry.TRANSFORMS')
            if 'seed' in inspect.signature(cls.__init__).parameters:
                step = dict(step, seed=int(seed))
                seeded.append(_type_name(step))
        out.append(step)
    return out, seeded


def run_audit(cfg: Config,
              split: str = 'train',
              max_samples: Optional[int] = None,
              skip_patterns: Iterable[str] = DEFAULT_SKIP_PATTERNS,
              seed: Optional[int] = None,
              log_every: int = 0) -> Tuple[TargetAudit, List[str]]:
    """Run the split's target pipeline and accumulate the audit.

    Args:
        cfg (Config): Full config with a top-level ``bev_grid`` (its
            ``custom_imports`` already imported, as :meth:`Config.fromfile`
            does).
        split (str): ``'train'``, ``'val'`` or ``'test'``.
        max_samples (int, optional): Audit only the first N samples.
        skip_patterns (Iterable[str]): See :func:`select_steps`; empty keeps
            every step (the packer then removes the keys the audit reads).
        seed (int, optional): The ``seed`` of every step that takes one
            (:func:`seed_steps`: the ``ActionSampler``'s action noise in
            training mode), and of Python's and numpy's global generators
            (for steps that use those). None keeps the config's step seeds
            and seeds the global generators with 0.
        log_every (int): Print progress every N samples (0: never).

    Returns:
        tuple[TargetAudit, list[str]]: The audit and the dropped step types.
    """
    from mmengine.registry import init_default_scope

    from mmdet3d.registry import DATASETS

    init_default_scope(cfg.get('default_scope', 'mmdet3d'))
    grid = BEVGrid.from_config(cfg)
    dataset_cfg = split_dataset_cfg(cfg, split)
    steps, dropped = select_steps(dataset_cfg.pop('pipeline'), skip_patterns)
    if seed is not None:
        steps, _ = seed_steps(steps, seed)
    # The dataset builds the steps: it gives them its grid and image scale.
    dataset_cfg['pipeline'] = steps
    dataset = DATASETS.build(dataset_cfg)
    transforms = dataset.pipeline.transforms
    names = [type(t).__name__ for t in transforms]
    audit = TargetAudit(grid)
    random.seed(0 if seed is None else seed)
    np.random.seed(0 if seed is None else seed)
    num = len(dataset) if max_samples is None else min(
        len(dataset), int(max_samples))
    if num == 0:
        raise ValueError(f'{split} split of {cfg.filename} has no sample to '
                         'audit')
    for idx in range(num):
        step_times = {}
        start = time.perf_counter()
        results = dataset.get_data_info(idx)
        step_times['get_data_info'] = time.perf_counter() - start
        for name, transform in zip(names, transforms):
            t0 = time.perf_counter()
            results = transform(results)
            step_times[name] = (
                step_times.get(name, 0.0) + time.perf_counter() - t0)
            if results is None:
                raise RuntimeError(f'pipeline step {name} dropped sample '
                                   f'{idx} (returned None); the audit needs '
                                   'every sample')
        audit.add(
            results, time_s=time.perf_counter() - start, step_times=step_times)
        if log_every and (idx + 1) % log_every == 0:
            print(f'[{idx + 1}/{num}] samples audited', flush=True)
    return audit, dropped


def report_audit(audit: TargetAudit, dropped: Sequence[str], out_dir: str,
                 config: str, split: str) -> dict:
    """Print the audit table and write its figures and JSON summary.

    Args:
        audit (TargetAudit): A non-empty audit.
        dropped (Sequence[str]): Pipeline step types left out (named in the
            title and the JSON).
        out_dir (str): Output folder (created): ``target_histograms.png``,
            ``coverage_heatmap.png``, ``audit_summary.json``.
        config (str): Config path, for the title and the JSON.
        split (str): Split name, for the title and the JSON.

    Returns:
        dict: :meth:`TargetAudit.summary` plus ``config``, ``split`` and
        ``dropped_steps``.
    """
    from ..visualization.audit_figures import save_audit_figures

    os.makedirs(out_dir, exist_ok=True)
    title = (f'PAVER target audit: {osp.basename(config)}, split {split}, '
             f'steps dropped: {", ".join(dropped) or "none"}')
    print(audit.format_table(title))
    hist_path, heat_path = save_audit_figures(audit, out_dir)
    summary = audit.summary()
    summary.update(config=config, split=split, dropped_steps=list(dropped))
    json_path = osp.join(out_dir, 'audit_summary.json')
    with open(json_path, 'w') as f:
        json.dump(summary, f, indent=1)
    print(f'wrote {hist_path}\nwrote {heat_path}\nwrote {json_path}')
    return summary
