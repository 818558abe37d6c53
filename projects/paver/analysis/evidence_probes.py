"""Frozen linear probes of the evidence class for two checkpoints side by
side over a dataset split (the library side of
``tools/analysis/evidence_probes.py``; docs in that tool)."""
import os.path as osp
from typing import List, Optional, Sequence

import numpy as np
import torch
from mmengine.config import Config
from mmengine.logging import print_log

from ..structures.paver_targets import stack_targets
from .frozen_model import (build_frozen_model, build_split, forward_bev,
                           iterate_batches)
from .probes import (ProbeDataset, format_per_class_table, format_probe_table,
                     probe_regions, region_masks, select_cells)

__all__ = ['probe_names', 'run_evidence_probes']


def probe_names(checkpoints: Sequence[str],
                names: Optional[Sequence[str]] = None) -> List[str]:
    """Column names of the checkpoints: ``names`` if given, else the file
    names without extension, prefixed ``A:`` / ``B:`` when they coincide."""
    if names is not None:
        if len(names) != len(checkpoints):
            raise ValueError(f'{len(names)} names for {len(checkpoints)} '
                             'checkpoints')
        return list(names)
    out = [osp.splitext(osp.basename(c))[0] for c in checkpoints]
    if len(set(out)) < len(out):
        out = [f'{chr(ord("A") + k)}:{n}' for k, n in enumerate(out)]
    return out


def run_evidence_probes(cfg: Config,
                        checkpoints: Sequence[str],
                        names: Optional[Sequence[str]] = None,
                        split: str = 'val',
                        ring_radius: float = 3.0,
                        max_cells: int = 400,
                        test_fraction: float = 0.3,
                        c_reg: float = 1.0,
                        max_iter: int = 500,
                        seed: int = 0,
                        batch_size: int = 1,
                        num_workers: int = 0,
                        max_samples: Optional[int] = None,
                        device: Optional[str] = None) -> dict:
    """Probe the BEV features of every checkpoint on the same cells, by
    region, and log the tables.

    Args:
        cfg (Config): Config with its registries imported
            (:func:`projects.paver.engine.runner_setup.import_registries`).
        checkpoints (Sequence[str]): Checkpoint paths or ``'random'``.
        names (Sequence[str], optional): Column names; see
            :func:`probe_names`.
        split (str): ``'train'``, ``'val'`` or ``'test'``.
        ring_radius (float): Adjacent-ring width, BEV cells.
        max_cells (int): Cells drawn per region and sample.
        test_fraction (float): Held-out share (scenes, else samples).
        c_reg (float): Inverse L2 strength of the probe.
        max_iter (int): Solver iterations.
        seed (int): Seed of the cell choice, the split, the solver and the
            ``'random'`` initialisation.
        batch_size (int): Samples per forward pass.
        num_workers (int): Data loader workers.
        max_samples (int, optional): Only the first N samples of the split.
        device (str, optional): Torch device; cuda if available when None.

    Returns:
        dict: ``results`` (name -> region -> :func:`.probes.fit_probe` dict
        with ``split`` and ``class_counts``), ``names``, ``table`` (the
        logged text), ``num_samples``.
    """
    names = probe_names(checkpoints, names)
    device = device or ('cuda' if torch.cuda.is_available() else 'cpu')
    dataset = build_split(cfg, split)
    models = [
        build_frozen_model(cfg, ckpt, device, seed=seed)
        for ckpt in checkpoints
    ]
    num = len(dataset) if max_samples is None else min(
        len(dataset), max_samples)
    data = {name: ProbeDataset() for name in names}
    for indices, batch in iterate_batches(dataset, range(num), batch_size,
                                          num_workers):
        # Every model sees the same preprocessed batch.
        bevs = []
        samples = None
        for model in models:
            bev, samples = forward_bev(model, batch)
            bevs.append(bev.float().cpu().numpy())
        gt = stack_targets(
            samples, ('corridor_mask', 'evidence_map'),
            device=torch.device('cpu'))
        for b, idx in enumerate(indices):
            regions = region_masks(gt['corridor_mask'][b].numpy(), ring_radius)
            # Cell choice depends on the sample only, not on the model.
            rng = np.random.default_rng([seed, idx])
            cells = select_cells(regions, max_cells, rng)
            scene = str(samples[b].metainfo.get('scene_token', ''))
            evidence = gt['evidence_map'][b].numpy()
            for name, bev in zip(names, bevs):
                data[name].add(
                    bev[b], evidence, cells, sample_id=idx, scene=scene)
    results = {
        name: probe_regions(
            data[name],
            test_fraction=test_fraction,
            seed=seed,
            c_reg=c_reg,
            max_iter=max_iter)
        for name in names
    }
    table = '\n'.join([
        format_probe_table(results, ring_radius=ring_radius),
        format_per_class_table(results),
        f'checkpoints: {list(checkpoints)}; split: {split}; {num} samples'
    ])
    print_log(table, logger='current')
    return dict(results=results, names=names, table=table, num_samples=num)
