"""Valid-return and local-ground rules of the evidence map, as one object.

:class:`ReturnRules` names, documents and checks the rules once; the numba
kernels take them as a :class:`KernelRules` named tuple (numba compiles
named tuples of plain numbers, not dataclasses).
"""
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, NamedTuple, Optional, Tuple, Union

__all__ = ['ReturnRules', 'KernelRules', 'RulesLike']


class KernelRules(NamedTuple):
    """The rules as the numba kernels read them: :class:`ReturnRules`' fields
    as plain floats plus the shape of the coarse ground grid."""

    min_range: float
    self_box: Tuple[float, float, float, float]
    obstacle_height: float
    max_height: float
    ground_cell: float
    ground_margin: float
    ground_rows: int
    ground_cols: int
    ground_max_slope: float


@dataclass(frozen=True)
class ReturnRules:
    """Which LiDAR returns count, and which of them are obstacles.

    A return is used when it is finite, at least ``min_range`` from the
    sensor in xy and outside ``self_box``; its height is measured above the
    *local* ground (:mod:`~projects.paver.ops.ground_estimate`); above
    ``max_height`` it is dropped, above ``obstacle_height`` it is an
    obstacle, else ground. Where the local ground is unknown (no usable
    return on the ground grid) the return is dropped: no ray. Defaults
    (ours, docs/method.md section 3) and why:

    - ``min_range=2.0`` m: on the nuScenes demo sweep 25 % of the points lie
      within 2 m of the sensor (roof and near-zero returns) and none between
      2.0 and 3.0 m (the roof hides the ground closer than about 3.5 m), so
      2 m drops exactly those.
    - ``self_box=(-1.0, -1.8, 1.0, 2.7)``: the ego footprint (Renault Zoe
      4.08 x 1.73 m, the LiDAR 0.94 m ahead of the rear axle: bumpers at
      y = -1.60 / +2.48 m) plus mirrors and 0.2 m margin; catches bonnet
      returns beyond ``min_range``.
    - ``obstacle_height=0.3`` m: above curbs (0.10-0.15 m) and the ground
      estimate's slope error, below the lowest vehicle sills and barriers.
    - ``max_height=2.0`` m: the ego is 1.56 m tall. Higher returns
      (canopies, signs, upper facades) are overhangs the ego passes under;
      their rays climb above the sensor, over cars, so they would free the
      occluded ground behind.
    - ``ground_cell=1.0`` m: a curb lies in one or two cells (the raised
      sidewalk beside the demo road, 0.3-0.35 m up, is its own ground, only
      its curb is an obstacle).
    - ``ground_max_slope=0.06``: in the LiDAR frame the demo road climbs
      ~2.7 % (the sensor is pitched ~1.4 deg); 3 % still paints it, 6 %
      leaves room for grade changes; 10 % lets the envelope rise so fast
      beyond the last ground ring (~25 m ahead) that a barrier's returns
      0.4 m above its base count as ground.
    - ``ground_margin=10.0`` m: returns just outside the BEV range (whose
      rays still cross it) get a local ground too.

    Args:
        min_range (float): Smallest xy distance to the sensor origin,
            metres, >= 0.
        self_box (tuple[float, float, float, float]): Ego footprint
            ``(x_min, y_min, x_max, y_max)``, LiDAR frame, metres (closed
            box); returns inside are dropped.
        obstacle_height (float): Height above the local ground, metres,
            above which a return is an obstacle.
        max_height (float): Height above the local ground, metres, above
            which a return (and its ray) is dropped; > ``obstacle_height``.
        ground_cell (float): Side of a ground-estimate cell, metres, > 0.
        ground_max_slope (float): Fastest ground rise, metres per metre,
            >= 0.
        ground_margin (float): The ground grid extends the BEV range by this
            on every side, metres, >= 0.

    Raises:
        ValueError: naming the field that is out of range.
    """

    min_range: float = 2.0
    self_box: Tuple[float, float, float, float] = (-1.0, -1.8, 1.0, 2.7)
    obstacle_height: float = 0.3
    max_height: float = 2.0
    ground_cell: float = 1.0
    ground_max_slope: float = 0.06
    ground_margin: float = 10.0

    def __post_init__(self) -> None:
        # Frozen: normalise through object.__setattr__ so that the kernels
        # always get plain floats (numba specialises on the argument types).
        for f in fields(self):
            if f.name == 'self_box':
                continue
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f'ReturnRules.{f.name} must be a number, '
                                 f'got {value!r}') from None
            if not math.isfinite(value):
                raise ValueError(f'ReturnRules.{f.name} must be finite, got '
                                 f'{value}')
            object.__setattr__(self, f.name, value)
        box = tuple(self.self_box)
        if len(box) != 4:
            raise ValueError('ReturnRules.self_box must be (x_min, y_min, '
                             f'x_max, y_max), got {self.self_box!r}')
        box = tuple(float(b) for b in box)
        if not (box[0] <= box[2] and box[1] <= box[3]):
            raise ValueError('ReturnRules.self_box needs x_min <= x_max and '
                             f'y_min <= y_max, got {box}')
        object.__setattr__(self, 'self_box', box)
        for name in ('min_range', 'ground_max_slope', 'ground_margin'):
            if getattr(self, name) < 0:
                raise ValueError(f'ReturnRules.{name} must be >= 0, got '
                                 f'{getattr(self, name)}')
        if not self.ground_cell > 0:
            raise ValueError('ReturnRules.ground_cell must be > 0 m, got '
                             f'{self.ground_cell}')
        if not self.max_height > self.obstacle_height:
            raise ValueError('ReturnRules.max_height must exceed '
                             f'obstacle_height, got {self.max_height} <= '
                             f'{self.obstacle_height}')

    @classmethod
    def build(cls, rules: 'RulesLike' = None) -> 'ReturnRules':
        """Rules from ``None`` (the defaults), a mapping of fields (a config
        dict) or a ``ReturnRules``."""
        if rules is None:
            return cls()
        if isinstance(rules, ReturnRules):
            return rules
        if isinstance(rules, Mapping):
            names = {f.name for f in fields(cls)}
            unknown = sorted(set(rules) - names)
            if unknown:
                raise ValueError(f'ReturnRules: unknown fields {unknown}; '
                                 f'expected some of {sorted(names)}')
            return cls(**rules)
        raise ValueError('ReturnRules.build: expected None, a dict or '
                         f'ReturnRules, got {rules!r}')

    def kernel_rules(self, ground_rows: int, ground_cols: int) -> KernelRules:
        """The rules for the numba kernels.

        Args:
            ground_rows, ground_cols (int): Shape of the coarse ground grid
                (:func:`~projects.paver.ops.ground_estimate.ground_grid_shape`
                of the BEV grid with ``ground_cell`` and ``ground_margin``).

        Returns:
            KernelRules: Every field of these rules plus the ground grid's
            shape.
        """
        return KernelRules(
            min_range=self.min_range,
            self_box=self.self_box,
            obstacle_height=self.obstacle_height,
            max_height=self.max_height,
            ground_cell=self.ground_cell,
            ground_margin=self.ground_margin,
            ground_rows=int(ground_rows),
            ground_cols=int(ground_cols),
            ground_max_slope=self.ground_max_slope)

    def to_dict(self) -> dict:
        """The config form: every field by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


RulesLike = Optional[Union[ReturnRules, Mapping[str, Any]]]
