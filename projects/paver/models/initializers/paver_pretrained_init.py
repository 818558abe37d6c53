"""``init_cfg=dict(type='PaverPretrained', ...)``: load the PAVER encoder
into an mmengine-based downstream model, loudly."""
import os.path as osp
import re
from collections import OrderedDict
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn
from mmengine.logging import print_log
from mmengine.model import is_model_wrapper
from mmengine.model.weight_init import update_init_info
from mmengine.registry import WEIGHT_INITIALIZERS

from ...transfer import (checkpoint_kind, compare, format_problems,
                         is_transferable, non_finite, read_checkpoint,
                         revise_keys)

Mapping_ = Union[Mapping[str, str], Sequence[Tuple[str, str]]]


def _pairs(mapping: Optional[Mapping_]) -> List[Tuple[str, str]]:
    if not mapping:
        return []
    items = mapping.items() if isinstance(mapping, Mapping) else mapping
    pairs = []
    for item in items:
        if len(item) != 2:
            raise ValueError(f'PaverPretrained: mapping entry {item!r} must '
                             'be a (checkpoint_prefix, model_prefix) pair')
        pairs.append((str(item[0]), str(item[1])))
    return pairs


def _prefix_revise(pairs: Sequence[Tuple[str, str]]) -> List[Tuple[str, str]]:
    """``(old_prefix, new_prefix)`` pairs as ``revise_keys`` regexes."""
    return [('^' + re.escape(src), dst.replace('\\', r'\\'))
            for src, dst in pairs]


# Headers of the problem list: the module is what is expected.
_TITLES = {
    'missing': 'missing (in model, not in checkpoint)',
    'unexpected': 'unexpected (in checkpoint, not in model)',
    'mismatched': 'shape-mismatched',
}


def _encoder_tensors(state_dict: Mapping[str, torch.Tensor],
                     prefix: Optional[str]) -> 'OrderedDict':
    """The transferable tensors, restricted to ``prefix`` and stripped of
    it (mmengine's ``Pretrained`` semantics)."""
    encoder = OrderedDict(
        (k, v) for k, v in state_dict.items() if is_transferable(k))
    if prefix:
        encoder = OrderedDict((k[len(prefix):], v) for k, v in encoder.items()
                              if k.startswith(prefix))
    return encoder


def _match(module: nn.Module, source: Mapping[str, torch.Tensor],
           pairs: Sequence[Tuple[str, str]],
           prefix: Optional[str]) -> Dict[str, object]:
    """Compare ``source`` (module names) with ``module``'s state dict.

    Returns:
        dict: ``loaded`` (OrderedDict key -> tensor), ``missing``,
        ``unexpected``, ``mismatched`` ((key, shape) lists) and
        ``num_fresh``: module tensors outside the encoder (decoders,
        heads), left to their own initialisation. A module tensor the
        checkpoint lacks is missing only when it maps back to an encoder
        key.
    """
    own = module.state_dict()
    problems = compare(
        OrderedDict((k, tuple(v.shape)) for k, v in source.items()),
        OrderedDict((k, tuple(v.shape)) for k, v in own.items()))
    back = [(dst, src) for src, dst in pairs]
    absent = [k for k, _ in problems['missing']]
    # Module key -> the checkpoint key it would be read from.
    sources = [(prefix or '') + k
               for k in revise_keys(absent, _prefix_revise(back))]
    missing = [
        item for item, k in zip(problems['missing'], sources)
        if is_transferable(k)
    ]
    return dict(
        loaded=OrderedDict((k, source[k]) for k, _ in problems['matched']),
        missing=missing,
        unexpected=problems['unexpected'],
        mismatched=problems['mismatched'],
        num_fresh=len(problems['missing']) - len(missing))


def _report(found: Dict[str, object], where: str, kind: str, num_encoder: int,
            prefix: Optional[str], allow_partial: bool, allow_empty: bool,
            logger: str) -> None:
    """Log the counts; raise on NaN/inf, or on an empty or partial load
    that is not allowed."""
    loaded, missing = found['loaded'], found['missing']
    unexpected, mismatched = found['unexpected'], found['mismatched']
    summary = (f'PaverPretrained: {where}: {len(loaded)} loaded, '
               f'{len(missing)} missing, {len(unexpected)} unexpected, '
               f'{len(mismatched)} shape-mismatched encoder tensors; '
               f'{found["num_fresh"]} other tensors keep their own init')
    details = format_problems(
        dict(missing=missing, unexpected=unexpected, mismatched=mismatched),
        limit=10,
        titles=_TITLES,
        found='checkpoint',
        expected='model',
        shape_prefix='')
    # NaN / inf weights (a diverged run) would silently poison every
    # downstream step; the export tool refuses them too.
    bad = non_finite(loaded)
    if bad:
        raise RuntimeError(
            f'PaverPretrained: {where}: {len(bad)} encoder tensors hold NaN '
            'or inf values, refusing to load them:\n' +
            '\n'.join(f'  {k}: {what}' for k, what in bad[:10]) +
            (f'\n  ... and {len(bad) - 10} more' if len(bad) > 10 else ''))
    if not loaded:
        msg = (f'{summary}\nnothing of the encoder loads (checkpoint kind: '
               f'{kind}, {num_encoder} encoder tensors' +
               (f' under {prefix!r}' if prefix else '') + ')' +
               (f'\n{details}' if details else ''))
        if not allow_empty:
            raise RuntimeError(msg)
        print_log(msg, logger=logger, level=30)
    elif missing or unexpected or mismatched:
        msg = f'{summary}\nonly part of the encoder loads:\n{details}'
        if not allow_partial:
            raise RuntimeError(msg)
        print_log(msg, logger=logger, level=30)
    else:
        print_log(summary, logger=logger)


def load_encoder_weights(module: nn.Module,
                         checkpoint: str,
                         prefix: Optional[str] = None,
                         mapping: Optional[Mapping_] = None,
                         map_location: str = 'cpu',
                         allow_partial: bool = False,
                         allow_empty: bool = False,
                         logger: str = 'current') -> Dict[str, object]:
    """Copy the encoder sub-tree of a checkpoint into ``module``.

    Only the transferable keys (see
    :mod:`projects.paver.transfer.encoder_keys`) are read, so the PAVER
    head of a full pretraining checkpoint is never loaded. Names are then:

    1. restricted to ``prefix`` and stripped of it (mmengine's ``Pretrained``
       semantics: ``prefix='img_backbone.'`` loads into a backbone module);
    2. renamed by ``mapping``: ``(checkpoint_prefix, model_prefix)`` pairs,
       applied in order as mmengine's ``revise_keys``, for downstream
       models whose layout differs (e.g.
       ``('pts_bbox_head.transformer.encoder.', 'bev_encoder.')``).

    Counts (against ``module.state_dict()``):
      * loaded: in both, same shape, copied;
      * shape-mismatched: in both, shape differs, not copied;
      * unexpected: encoder tensors of the checkpoint the module lacks;
      * missing: module tensors that map back to an encoder key the
        checkpoint does not have;
      * fresh: module tensors outside the encoder (decoders, heads), left
        to their own initialisation.

    Args:
        module (nn.Module): Model (or sub-module) to fill.
        checkpoint (str): PAVER checkpoint or an export of
            tools/export_encoder.py.
        prefix (str, optional): Sub-tree of the checkpoint for ``module``.
        mapping (Mapping | Sequence[tuple[str, str]], optional): Renames.
        map_location (str): ``torch.load`` location. Defaults to 'cpu'.
        allow_partial (bool): Warn instead of raising when some encoder
            tensors are missing, unexpected or shape-mismatched.
        allow_empty (bool): Warn instead of raising when nothing loads.
        logger (str): mmengine logger name.

    Returns:
        dict: ``checkpoint``, ``kind``, ``loaded``, ``missing``,
        ``unexpected``, ``mismatched`` (key lists), ``num_fresh`` (int).

    Raises:
        RuntimeError: Nothing loaded, or only part of the encoder, naming
            the checkpoint and the offending keys with shapes; or tensors
            holding NaN / inf, named with their counts.
    """
    if is_model_wrapper(module):
        module = module.module
    pairs = _pairs(mapping)
    ckpt, state_dict = read_checkpoint(checkpoint, map_location=map_location)
    kind = checkpoint_kind(ckpt, state_dict)
    encoder = _encoder_tensors(state_dict, prefix)
    source = OrderedDict(
        zip(revise_keys(encoder, _prefix_revise(pairs)), encoder.values()))
    if len(source) != len(encoder):
        raise ValueError(f'PaverPretrained: mapping {pairs} maps several '
                         f'keys of {checkpoint} to one name')
    found = _match(module, source, pairs, prefix)
    where = (f'{checkpoint}' + (f' (prefix {prefix!r})' if prefix else '') +
             f' into {type(module).__name__}')
    _report(found, where, kind, len(encoder), prefix, allow_partial,
            allow_empty, logger)
    if found['loaded']:
        with torch.no_grad():
            result = module.load_state_dict(found['loaded'], strict=False)
        # Every key was checked above; anything left here is a bug.
        assert not result.unexpected_keys, result.unexpected_keys
    return dict(
        checkpoint=checkpoint,
        kind=kind,
        loaded=list(found['loaded']),
        missing=[k for k, _ in found['missing']],
        unexpected=[k for k, _ in found['unexpected']],
        mismatched=[k for k, _ in found['mismatched']],
        num_fresh=found['num_fresh'])


def _init_children_first(module: nn.Module) -> None:
    """Run the pending ``init_weights`` of ``module``'s children now.

    ``BaseModule.init_weights`` defers only ``type='Pretrained'`` until after
    the children; any other initialiser of a module runs *before* its
    children's ``init_weights`` (ResNet's Kaiming, the transformer's
    xavier), which would overwrite what we load. Running them first and
    marking them initialised makes the load final.
    """
    for child in module.children():
        if is_model_wrapper(child) and not hasattr(child, 'init_weights'):
            child = child.module
        if hasattr(child,
                   'init_weights') and not getattr(child, 'is_init', False):
            child.init_weights()
            if hasattr(child, '_params_init_info'):
                update_init_info(
                    child,
                    init_info=f'Initialized by user-defined `init_weights`'
                    f' in {child.__class__.__name__} ')
            # Overridden init_weights (VAD-style heads) may not set it.
            if hasattr(child, '_is_init'):
                child._is_init = True
            else:
                child.is_init = True


# Registered in mmengine's root registry so every scope (mmdet3d, mmdet,
# none) resolves it, as mmengine's own 'Pretrained'.
@WEIGHT_INITIALIZERS.register_module(name='PaverPretrained')
class PaverPretrainedInit:
    """Initialise a module from the PAVER encoder of a checkpoint.

    Use it as the downstream model's (or a sub-module's) ``init_cfg``::

        model = dict(
            type='MyBEVDetector',
            init_cfg=dict(type='PaverPretrained',
                          checkpoint='paver_vad-tiny_encoder.pth'))

    With ``prefix='img_backbone.'`` on ``model.img_backbone.init_cfg`` only
    that sub-tree loads. See :func:`load_encoder_weights` for the counts and
    the failure rules (by default nothing or a partial encoder raises).

    mmengine applies a module's own ``init_cfg`` list in order, so put this
    entry last in a list (an initialiser after it would overwrite the load).
    For mmcv 1.x models such as the original VAD use ``load_from`` instead:
    their heads override ``init_weights`` and this registry is mmengine's.

    Args:
        checkpoint (str): PAVER checkpoint or encoder export.
        prefix (str, optional): Checkpoint sub-tree for this module.
        mapping (Mapping | Sequence[tuple[str, str]], optional):
            ``(checkpoint_prefix, model_prefix)`` renames.
        map_location (str): ``torch.load`` location. Defaults to 'cpu'.
        allow_partial (bool): Warn instead of raising on a partial load.
        allow_empty (bool): Warn instead of raising when nothing loads.
        init_children_first (bool): Run the children's pending
            ``init_weights`` before loading (see
            :func:`_init_children_first`). Defaults to True.
    """

    def __init__(self,
                 checkpoint: str,
                 prefix: Optional[str] = None,
                 mapping: Optional[Mapping_] = None,
                 map_location: str = 'cpu',
                 allow_partial: bool = False,
                 allow_empty: bool = False,
                 init_children_first: bool = True) -> None:
        if not isinstance(checkpoint, str) or not checkpoint:
            raise ValueError('PaverPretrained: checkpoint must be a path, '
                             f'got {checkpoint!r}')
        self.checkpoint = checkpoint
        self.prefix = prefix
        self.mapping = _pairs(mapping)
        self.map_location = map_location
        self.allow_partial = allow_partial
        self.allow_empty = allow_empty
        self.init_children_first = init_children_first
        self.report: Optional[Dict[str, object]] = None

    def __call__(self, module: nn.Module) -> None:
        if not osp.isfile(self.checkpoint):
            raise FileNotFoundError(
                f'PaverPretrained: checkpoint not found: {self.checkpoint}')
        if self.init_children_first:
            _init_children_first(module)
        self.report = load_encoder_weights(
            module,
            self.checkpoint,
            prefix=self.prefix,
            mapping=self.mapping,
            map_location=self.map_location,
            allow_partial=self.allow_partial,
            allow_empty=self.allow_empty)
        if hasattr(module, '_params_init_info'):
            update_init_info(module, init_info=self._get_init_info())

    def _get_init_info(self) -> str:
        return (f'{self.__class__.__name__}: load the PAVER encoder from '
                f'{self.checkpoint}')

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(checkpoint={self.checkpoint!r}, '
                f'prefix={self.prefix!r}, mapping={self.mapping!r}, '
                f'allow_partial={self.allow_partial}, '
                f'allow_empty={self.allow_empty})')
