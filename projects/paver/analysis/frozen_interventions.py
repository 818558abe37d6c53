"""The frozen-predictor controls of a pretrained PAVER model over a dataset
split (the library side of ``tools/analysis/frozen_interventions.py``;
docs in that tool)."""
from typing import Dict, Iterator, Optional, Sequence, Tuple

import torch
from mmengine.config import Config
from mmengine.logging import print_log
from torch import nn

from ..structures import BEVGrid
from ..structures.paver_targets import stack_targets
from .frozen_controls import (CONTROL_FIELDS, InterventionAccumulator,
                              format_table, run_controls)
from .frozen_model import (build_frozen_model, build_split, forward_bev,
                           iterate_batches, scene_tokens_of)
from .interventions import (INTERVENTIONS, cross_scene_donors,
                            cross_scene_order, make_cell_permutation)

__all__ = ['intervention_names', 'run_frozen_interventions']


def intervention_names(names: Sequence[str]) -> Tuple[str, ...]:
    """The rows to evaluate: ``'correct'`` first (the reference of the
    deltas), then ``names`` in their order, each once.

    Raises:
        KeyError: naming an unknown intervention.
    """
    unknown = [n for n in names if n not in INTERVENTIONS]
    if unknown:
        raise KeyError(f'unknown interventions {unknown}; expected some of '
                       f'{INTERVENTIONS}')
    rows = ['correct'] + [n for n in names if n != 'correct']
    return tuple(dict.fromkeys(rows))


def run_frozen_interventions(cfg: Config,
                             checkpoint: str,
                             split: str = 'val',
                             interventions: Sequence[str] = INTERVENTIONS,
                             num_bootstrap: int = 1000,
                             alpha: float = 0.05,
                             bootstrap_unit: str = 'scene',
                             seed: int = 0,
                             batch_size: int = 1,
                             num_workers: int = 0,
                             max_samples: Optional[int] = None,
                             device: Optional[str] = None) -> dict:
    """Evaluate the frozen encoder + head with correct input and under the
    interventions, and log the paper's table.

    Args:
        cfg (Config): Config with its registries imported
            (:func:`projects.paver.engine.runner_setup.import_registries`)
            and a top-level ``bev_grid``.
        checkpoint (str): A pretraining checkpoint (with ``paver_head.*``
            weights), or ``'random'`` (see
            :func:`.frozen_model.build_frozen_model`).
        split (str): ``'train'``, ``'val'`` or ``'test'``.
        interventions (Sequence[str]): Rows; see :func:`intervention_names`.
        num_bootstrap (int): Bootstrap resamples B.
        alpha (float): 1 - interval confidence.
        bootstrap_unit (str): ``'scene'`` or ``'sample'``: what the
            bootstrap resamples.
        seed (int): Seed of the permutations, the order and the bootstrap.
        batch_size (int): Samples per forward pass (no result depends on
            it).
        num_workers (int): Data loader workers.
        max_samples (int, optional): Only the first N samples of the split.
        device (str, optional): Torch device; cuda if available when None.

    Returns:
        dict: ``results`` (the :meth:`InterventionAccumulator.summarize`
        dict), ``table`` (the logged text), ``num_samples``,
        ``same_scene_donors`` (cross-scene donors from the recipient's own
        scene).
    """
    if bootstrap_unit not in ('scene', 'sample'):
        raise ValueError("bootstrap_unit must be 'scene' or 'sample', got "
                         f'{bootstrap_unit!r}')
    names = intervention_names(interventions)
    device = device or ('cuda' if torch.cuda.is_available() else 'cpu')
    grid = BEVGrid.from_config(cfg)
    dataset = build_split(cfg, split)
    model = build_frozen_model(
        cfg, checkpoint, device, seed=seed, require_prefixes=('paver_head.', ))
    scenes_all = scene_tokens_of(dataset)
    num = len(dataset) if max_samples is None else min(
        len(dataset), max_samples)
    scenes_all = scenes_all[:num]
    order = cross_scene_order(scenes_all, seed=seed)
    donors = cross_scene_donors(order)
    same_scene = int(
        sum(scenes_all[i] == scenes_all[donors[i]] for i in range(num)))
    cell_perm = make_cell_permutation(grid.h, grid.w, seed=seed)
    acc = InterventionAccumulator(names)
    print_log(
        f'{num} samples of {len(set(scenes_all))} scenes on {device}; '
        f'cross-scene donors from the same scene: {same_scene}',
        logger='current')

    batches = _control_batches(model, dataset, order[:num].tolist(),
                               bootstrap_unit, batch_size, num_workers)
    run_controls(batches, model.paver_head, acc, cell_perm, seed=seed)
    summary: Dict[str, dict] = acc.summarize(
        num_bootstrap=num_bootstrap, seed=seed, alpha=alpha)
    table = _report(
        summary, names, alpha, num_bootstrap, bootstrap_unit,
        f'checkpoint: {checkpoint}; split: {split}; BEV '
        f'{grid.h} x {grid.w}', same_scene, num)
    print_log(table, logger='current')
    return dict(
        results=summary,
        table=table,
        num_samples=num,
        same_scene_donors=same_scene)


def _control_batches(model: nn.Module, dataset, order: Sequence[int],
                     bootstrap_unit: str, batch_size: int,
                     num_workers: int) -> Iterator[tuple]:
    """``(F, targets, bootstrap groups, tokens, indices)`` per batch of the
    samples in ``order``, as :func:`.frozen_controls.run_controls` reads
    them."""
    for indices, batch in iterate_batches(dataset, order, batch_size,
                                          num_workers):
        bev, samples = forward_bev(model, batch)
        gt = stack_targets(samples, CONTROL_FIELDS, device=bev.device)
        tokens = [
            str(s.metainfo.get('token', i)) for s, i in zip(samples, indices)
        ]
        groups = [
            str(s.metainfo.get('scene_token', ''))
            if bootstrap_unit == 'scene' else t
            for s, t in zip(samples, tokens)
        ]
        yield bev, gt, groups, tokens, indices


def _report(summary: Dict[str, dict], names: Sequence[str], alpha: float,
            num_bootstrap: int, unit: str, run_line: str, same_scene: int,
            num: int) -> str:
    """The paper's table, the run's line and, with the cross-scene row, how
    many donors came from the recipient's own scene."""
    lines = [
        format_table(
            summary, alpha=alpha, num_bootstrap=num_bootstrap, unit=unit),
        run_line
    ]
    if 'cross_scene' in names:
        lines.append(f"cross-scene donors sharing the recipient's scene: "
                     f'{same_scene} of {num}')
    return '\n'.join(lines)
