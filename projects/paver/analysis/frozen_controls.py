"""Frozen-predictor controls: run the head under each intervention, pool the
BCE per scene, bootstrap scenes, format the paper's table.

The model-free pieces live here so that the numbers can be tested on
synthetic heads; :mod:`.frozen_interventions` feeds them a frozen model over
a dataset split (``tools/analysis/frozen_interventions.py``).
"""
from typing import (Callable, Dict, Iterable, List, Optional, Sequence, Tuple,
                    Union)

import numpy as np
import torch
from terminaltables import AsciiTable
from torch import Tensor

from ..evaluation.stats import bce_with_logits, scene_bootstrap
from .interventions import (INTERVENTION_LABELS, INTERVENTIONS,
                            cross_scene_bev, permute_actions, permute_cells,
                            zero_context)

#: ``gt`` fields :func:`run_controls` passes to the head and the accumulator,
#: in the order of :func:`evaluate_batch`'s arguments.
CONTROL_FIELDS = ('action_centers', 'action_states', 'corridor_mask',
                  'risk_target', 'unknown_target', 'target_valid')

# head_fn(bev (B,C,H,W), centers (B,S,T,2), states (B,S,T,4),
#         corridor_mask (B,H,W)) -> (risk_logit (B,S,T), unknown_logit (B,S,T))
HeadFn = Callable[[Tensor, Tensor, Tensor, Tensor], Tuple[Tensor, Tensor]]


def apply_intervention(
    name: str,
    bev: Tensor,
    centers: Tensor,
    states: Tensor,
    corridor_mask: Tensor,
    valid: Tensor,
    donor_bev: Optional[Tensor] = None,
    cell_perm: Optional[Tensor] = None,
    seed: Union[int,
                Sequence[int]] = 0) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
    """Head inputs under one intervention (see :mod:`.interventions`).

    Args:
        name (str): One of ``INTERVENTIONS``.
        bev (Tensor): F, (B, C, H, W).
        centers (Tensor): (B, S, T, 2). states (Tensor): (B, S, T, 4).
        corridor_mask (Tensor): (B, H, W) bool. valid (Tensor): (B, S, T).
        donor_bev (Tensor, optional): Donor features for ``'cross_scene'``.
        cell_perm (Tensor, optional): (H*W,) for ``'spatial_permutation'``.
        seed (int | Sequence[int]): Seed(s) of ``'action_permutation'``,
            see :func:`permute_actions`.

    Returns:
        tuple: ``(bev, centers, states, corridor_mask)`` for the head.
    """
    if name == 'correct':
        return bev, centers, states, corridor_mask
    if name == 'cross_scene':
        if donor_bev is None:
            raise ValueError(
                "apply_intervention('cross_scene') needs donor_bev")
        return cross_scene_bev(bev, donor_bev), centers, states, corridor_mask
    if name == 'zero_context':
        return zero_context(bev), centers, states, corridor_mask
    if name == 'spatial_permutation':
        if cell_perm is None:
            raise ValueError(
                "apply_intervention('spatial_permutation') needs cell_perm")
        return permute_cells(bev, cell_perm), centers, states, corridor_mask
    if name == 'action_permutation':
        states_p, centers_p, _, _ = permute_actions(
            states, centers, valid, seed=seed)
        return bev, centers_p, states_p, corridor_mask
    raise KeyError(f'unknown intervention {name!r}; expected one of '
                   f'{INTERVENTIONS}')


class InterventionAccumulator:
    """Per-sample sums of the risk / unknown BCE for every intervention.

    Args:
        names (Sequence[str]): Interventions to track; the first is the
            reference of the deltas (``'correct'``).
    """

    def __init__(self, names: Sequence[str] = INTERVENTIONS) -> None:
        self.names = tuple(names)
        self.scenes: Dict[str, List[str]] = {n: [] for n in self.names}
        self.tokens: Dict[str, List[str]] = {n: [] for n in self.names}
        self.counts: Dict[str, List[int]] = {n: [] for n in self.names}
        self.sums: Dict[str, Dict[str, List[float]]] = {
            n: dict(risk=[], unknown=[])
            for n in self.names
        }

    def add(self, name: str, risk_logit: Tensor, unknown_logit: Tensor,
            risk: Tensor, unknown: Tensor, valid: Tensor,
            scene_tokens: Sequence[str], tokens: Sequence[str]) -> None:
        """Add a batch of head outputs for intervention ``name``.

        Args:
            risk_logit, unknown_logit (Tensor): (B, S, T).
            risk, unknown (Tensor): Targets in [0, 1] (NaN allowed where
                invalid), (B, S, T). valid (Tensor): bool (B, S, T).
            scene_tokens, tokens (Sequence[str]): Length B.
        """
        valid_np = valid.detach().cpu().numpy().astype(bool)
        arrays = {
            'risk': (risk_logit, risk),
            'unknown': (unknown_logit, unknown),
        }
        for b in range(valid_np.shape[0]):
            sel = valid_np[b]
            for key, (logit, target) in arrays.items():
                lo = logit[b].detach().float().cpu().numpy()[sel]
                ta = target[b].detach().float().cpu().numpy()[sel]
                self.sums[name][key].append(
                    float(bce_with_logits(lo, ta).sum()))
            self.counts[name].append(int(sel.sum()))
            self.scenes[name].append(str(scene_tokens[b]))
            self.tokens[name].append(str(tokens[b]))

    def per_scene(self, name: str,
                  scenes: Sequence[str]) -> Dict[str, np.ndarray]:
        """Scene sums in the order of ``scenes``: ``risk``, ``unknown``
        (loss sums) and ``count`` (valid entries), each (N_scenes,)."""
        index = {s: k for k, s in enumerate(scenes)}
        out = {k: np.zeros(len(scenes)) for k in ('risk', 'unknown', 'count')}
        for b, scene in enumerate(self.scenes[name]):
            k = index[scene]
            out['risk'][k] += self.sums[name]['risk'][b]
            out['unknown'][k] += self.sums[name]['unknown'][b]
            out['count'][k] += self.counts[name][b]
        return out

    def summarize(self,
                  num_bootstrap: int = 1000,
                  seed: int = 0,
                  alpha: float = 0.05) -> Dict[str, dict]:
        """Point estimates, scene-bootstrap intervals and paired deltas.

        Returns:
            dict: ``{name: {'risk': bootstrap dict, 'unknown': ...,
            'num_samples', 'num_valid'}}``; see :func:`stats.scene_bootstrap`
            for the bootstrap dict. The deltas are ``name - names[0]``.
        """
        ref_name = self.names[0]
        ref_keys = sorted(zip(self.tokens[ref_name], self.scenes[ref_name]))
        scenes = sorted(set(self.scenes[ref_name]))
        ref = self.per_scene(ref_name, scenes)
        out = {}
        for name in self.names:
            if sorted(zip(self.tokens[name], self.scenes[name])) != ref_keys:
                raise ValueError(
                    f'intervention {name!r} was evaluated on other '
                    f'samples than {ref_name!r}')
            cur = self.per_scene(name, scenes)
            if not np.array_equal(cur['count'], ref['count']):
                raise ValueError(f'intervention {name!r}: valid-entry counts '
                                 f'differ from {ref_name!r}')
            row = dict(
                num_samples=len(self.tokens[name]),
                num_valid=int(cur['count'].sum()),
                num_scenes=len(scenes))
            for key in ('risk', 'unknown'):
                # Same seed for every row: the same scene draws everywhere.
                row[key] = scene_bootstrap(
                    cur[key],
                    cur['count'],
                    num_samples=num_bootstrap,
                    seed=seed,
                    alpha=alpha,
                    reference=ref[key])
            out[name] = row
        return out


def evaluate_batch(head_fn: HeadFn,
                   accumulator: InterventionAccumulator,
                   bev: Tensor,
                   centers: Tensor,
                   states: Tensor,
                   corridor_mask: Tensor,
                   risk: Tensor,
                   unknown: Tensor,
                   valid: Tensor,
                   scene_tokens: Sequence[str],
                   tokens: Sequence[str],
                   cell_perm: Tensor,
                   donor_bev: Optional[Tensor] = None,
                   seed: Union[int, Sequence[int]] = 0,
                   names: Optional[Sequence[str]] = None) -> None:
    """Run ``head_fn`` under the interventions on one batch and accumulate.

    ``'cross_scene'`` is skipped when ``donor_bev`` is None (the caller
    evaluates those samples once a donor is known).
    """
    names = accumulator.names if names is None else names
    with torch.no_grad():
        for name in names:
            if name == 'cross_scene' and donor_bev is None:
                continue
            args = apply_intervention(
                name,
                bev,
                centers,
                states,
                corridor_mask,
                valid,
                donor_bev=donor_bev,
                cell_perm=cell_perm,
                seed=seed)
            risk_logit, unknown_logit = head_fn(*args)
            accumulator.add(name, risk_logit, unknown_logit, risk, unknown,
                            valid, scene_tokens, tokens)


def run_controls(batches: Iterable[tuple],
                 head_fn: HeadFn,
                 accumulator: InterventionAccumulator,
                 cell_perm: Tensor,
                 seed: int = 0) -> None:
    """Evaluate every intervention of ``accumulator`` over a stream of batches.

    The stream must follow :func:`cross_scene_order`: the cross-scene donor
    of each sample is the sample before it (the first sample's is the last
    one, so its cross-scene row is evaluated at the end). Only one BEV map
    is kept between batches.

    Args:
        batches (Iterable[tuple]): ``(bev (B, C, H, W), gt, groups, tokens,
            indices)``; ``gt`` holds the :data:`CONTROL_FIELDS` (B, ...) as
            :func:`~projects.paver.structures.paver_targets.stack_targets`
            returns them;
            ``groups`` are the bootstrap units (scene tokens); ``indices``
            (B ints, the dataset indices) seed each sample's action
            permutation, so no result depends on the batch size.
        head_fn (HeadFn): The frozen head.
        accumulator (InterventionAccumulator): Receives the results.
        cell_perm (Tensor): (H*W,) cell permutation.
        seed (int): Base seed of the action permutation.
    """
    use_cross = 'cross_scene' in accumulator.names
    others = tuple(n for n in accumulator.names if n != 'cross_scene')
    first = None
    prev_bev = None
    for bev, gt, groups, tokens, indices in batches:
        head_args = tuple(gt[k] for k in CONTROL_FIELDS)
        evaluate_batch(
            head_fn,
            accumulator,
            bev,
            *head_args,
            groups,
            tokens,
            cell_perm,
            seed=[seed + int(i) for i in indices],
            names=others)
        if not use_cross:
            continue
        cross = dict(cell_perm=cell_perm, names=('cross_scene', ))
        if prev_bev is None:
            first = (bev[:1].clone(), [a[:1] for a in head_args],
                     list(groups[:1]), list(tokens[:1]))
            if bev.shape[0] > 1:
                evaluate_batch(
                    head_fn,
                    accumulator,
                    bev[1:],
                    *[a[1:] for a in head_args],
                    groups[1:],
                    tokens[1:],
                    donor_bev=bev[:-1],
                    **cross)
        else:
            evaluate_batch(
                head_fn,
                accumulator,
                bev,
                *head_args,
                groups,
                tokens,
                donor_bev=torch.cat([prev_bev, bev[:-1]]),
                **cross)
        prev_bev = bev[-1:].clone()
    if first is not None:
        bev0, args0, groups0, tokens0 = first
        evaluate_batch(
            head_fn,
            accumulator,
            bev0,
            *args0,
            groups0,
            tokens0,
            cell_perm,
            donor_bev=prev_bev,
            names=('cross_scene', ))


def _fmt(value: float, low: float, high: float, signed: bool = False) -> str:
    if not np.isfinite(value):
        return 'nan'
    sign = '+' if signed else ''
    return f'{value:{sign}.4f} [{low:{sign}.4f}, {high:{sign}.4f}]'


def format_table(summary: Dict[str, dict],
                 alpha: float = 0.05,
                 num_bootstrap: Optional[int] = None,
                 unit: str = 'scene') -> str:
    """The paper's layout: one row per input, risk and unknown BCE with
    their delta to correct input, each with its bootstrap interval
    (``unit``: what was resampled, 'scene' or 'sample')."""
    first = next(iter(summary.values()))
    conf = int(round(100 * (1 - alpha)))
    boot = f', B = {num_bootstrap}' if num_bootstrap else ''
    rows = [[
        'Input', 'Risk BCE', 'Delta risk', 'Unknown BCE', 'Delta unknown'
    ]]
    for k, (name, row) in enumerate(summary.items()):
        r, u = row['risk'], row['unknown']
        rows.append([
            INTERVENTION_LABELS.get(name, name),
            _fmt(r['mean'], r['low'], r['high']),
            '-' if k == 0 else _fmt(
                r['delta'], r['delta_low'], r['delta_high'], signed=True),
            _fmt(u['mean'], u['low'], u['high']),
            '-' if k == 0 else _fmt(
                u['delta'], u['delta_low'], u['delta_high'], signed=True),
        ])
    title = (f"Frozen-predictor controls: {first['num_samples']} samples, "
             f"{first['num_scenes']} bootstrap units ({unit}s), "
             f"{first['num_valid']} valid entries; "
             f'[{conf} % {unit}-bootstrap interval{boot}]')
    return '\n'.join([title, AsciiTable(rows).table])
