"""The downstream models an encoder export is made for, one entry each.

A target is declarative: the repository and config it mirrors, the
encoder numbers (:class:`EncoderSpec`, from which every key and shape
follows), and how its checkpoint names the encoder when they are not
PAVER's (``key_map``). Adding a downstream model is one more entry in
:data:`TARGETS`; the export, the inspect tool and the initialiser read it
from there.

Standard library only.
"""
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from .encoder_spec import EncoderSpec, Shape, expected_keys


@dataclass(frozen=True)
class DownstreamTarget:
    """One downstream model that loads the exported encoder.

    Args:
        name (str): Target name, as ``--target`` takes it.
        repo (str): GitHub repository the model lives in.
        config (str): The downstream config file it mirrors, relative to
            ``repo``.
        spec (EncoderSpec): The encoder numbers of that config.
        key_map (tuple[tuple[str, str]]): ``(paver_prefix,
            downstream_prefix)`` renames, first match wins; empty when the
            downstream checkpoint uses PAVER's (= VAD's) names.
        notes (str): What was checked to establish the names (shown by
            ``--help`` and the README).
    """
    name: str
    repo: str
    config: str
    spec: EncoderSpec
    key_map: Tuple[Tuple[str, str], ...] = ()
    notes: str = ''

    def downstream_key(self, key: str) -> str:
        """The downstream checkpoint's name of PAVER key ``key``."""
        for src, dst in self.key_map:
            if key.startswith(src):
                return dst + key[len(src):]
        return key

    def expected_keys(self) -> 'OrderedDict[str, Shape]':
        """Downstream key -> shape of every exported tensor, in order."""
        return OrderedDict((self.downstream_key(k), s)
                           for k, s in expected_keys(self.spec).items())


_VAD_NOTES = ("names and shapes are hustvl/VAD's (VADHead + VADPerception"
              'Transformer), which PAVER\'s state dict uses as is')

#: Every downstream target by name.
TARGETS: Dict[str, DownstreamTarget] = OrderedDict((t.name, t) for t in (
    DownstreamTarget(
        name='vad-tiny',
        repo='hustvl/VAD',
        config='projects/configs/VAD/VAD_tiny_e2e.py',
        spec=EncoderSpec(
            bev_h=100,
            bev_w=100,
            num_layers=3,
            num_levels=1,
            backbone_out_indices=(3, )),
        notes=_VAD_NOTES),
    DownstreamTarget(
        name='vad-base',
        repo='hustvl/VAD',
        config='projects/configs/VAD/VAD_base_e2e.py',
        spec=EncoderSpec(
            bev_h=200,
            bev_w=200,
            num_layers=6,
            num_levels=4,
            backbone_out_indices=(1, 2, 3)),
        notes=_VAD_NOTES),
))


def get_target(name: str) -> DownstreamTarget:
    """The target called ``name``.

    Raises:
        KeyError: No such target; the message lists the known ones.
    """
    if name not in TARGETS:
        raise KeyError(f'unknown downstream target {name!r}: expected one '
                       f'of {sorted(TARGETS)}')
    return TARGETS[name]


def target_of(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Name of the first target whose spec equals ``spec``, else None."""
    for name, target in TARGETS.items():
        if spec == target.spec:
            return name
    return None


def closest_target(spec: Optional[EncoderSpec]) -> Optional[str]:
    """Target with the same BEV size (then the same levels), else None.

    A damaged checkpoint (a layer removed) still has its BEV size, so it is
    compared against the target it was meant to be. Targets that share one
    spec (the same encoder under several downstream names) count once, by
    the first of them.
    """
    if spec is None:
        return None
    exact = target_of(spec)
    if exact is not None:
        return exact
    firsts: Dict[EncoderSpec, str] = OrderedDict()
    for name, target in TARGETS.items():
        firsts.setdefault(target.spec, name)
    same_bev = [
        n for s, n in firsts.items()
        if (s.bev_h, s.bev_w) == (spec.bev_h, spec.bev_w)
    ]
    if len(same_bev) == 1:
        return same_bev[0]
    same_levels = [
        n for s, n in firsts.items() if s.num_levels == spec.num_levels
    ]
    return same_levels[0] if len(same_levels) == 1 else None
