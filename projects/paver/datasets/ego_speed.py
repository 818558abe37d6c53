"""The ego-speed rules shared by the PAVER datasets.

A sample's speed comes from the first usable source: the vehicle's own
measurement (nuScenes' CAN bus, Bench2Drive's ``ego_vel``), else the
distance between neighbouring ego poses over their time difference, else
the configured default. One rule per kind of bad value:

- not a real number (a string such as ``"7.5"``, None, a bool):
  ``TypeError`` (the info file is corrupt; no fallback hides that);
- NaN or inf, negative (reversing), or above ``max_speed``: the source is
  skipped, and ``speed_fallback`` says which value was skipped and why.
"""
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np


def speed_problem(value: object, max_speed: float) -> str:
    """Why ``value`` is not a usable ego speed (m/s); '' when it is.

    Raises:
        TypeError: for a value that is not a real number.
    """
    if isinstance(value, (bool, str, bytes)) or not isinstance(
            value, (int, float, np.integer, np.floating)):
        raise TypeError(f'a speed must be a real number, got {value!r} '
                        f'({type(value).__name__})')
    value = float(value)
    if not np.isfinite(value):
        return f'not finite ({value})'
    if value < 0:
        return f'negative ({value:g} m/s: reversing)'
    if value > max_speed:
        return f'implausible ({value:g} m/s > max_speed {max_speed:g})'
    return ''


def pose_speed(sample: Dict, neighbours: Sequence[Optional[Dict]],
               max_pose_gap: float) -> Optional[float]:
    """Mean ground speed (m/s) to the neighbours within ``max_pose_gap``
    seconds: xy distance of the ``ego2global`` (4, 4) translations over the
    ``timestamp`` difference (s); None without such a neighbour."""
    speeds = []
    for other in neighbours:
        if other is None:
            continue
        dt = abs(other['timestamp'] - sample['timestamp'])
        if 0 < dt <= max_pose_gap:
            dxy = other['ego2global'][:2, 3] - sample['ego2global'][:2, 3]
            speeds.append(float(np.linalg.norm(dxy)) / dt)
    return float(np.mean(speeds)) if speeds else None


def assign_speed(sample: Dict,
                 measured: Optional[Tuple[str, str, object]],
                 neighbours: Sequence[Optional[Dict]],
                 max_pose_gap: float,
                 default_speed: float,
                 max_speed: float,
                 skipped: Sequence[str] = ()) -> None:
    """Set ``ego_speed``, ``speed_source`` and ``speed_fallback`` of
    ``sample`` from the first usable source.

    Args:
        sample (dict): The sample (``timestamp``, ``ego2global``).
        measured (tuple, optional): ``(source, label, value)`` of the
            vehicle's own measurement, e.g. ``('can_bus', 'can_bus
            (gt_ego_lcf_feat[7])', 7.25)``; None when there is none.
        neighbours (Sequence[dict | None]): Samples for the pose speed.
        max_pose_gap (float): See :func:`pose_speed`.
        default_speed (float): Last resort, m/s.
        max_speed (float): Largest plausible speed, m/s.
        skipped (Sequence[str]): Reasons already recorded (e.g. a missing
            measurement).
    """
    reasons: List[str] = list(skipped)
    if measured is not None:
        source, label, value = measured
        problem = speed_problem(value, max_speed)
        if not problem:
            sample.update(
                ego_speed=float(value),
                speed_source=source,
                speed_fallback='; '.join(reasons))
            return
        reasons.append(f'{label} {problem}')
    speed = pose_speed(sample, neighbours, max_pose_gap)
    problem = '' if speed is None else speed_problem(speed, max_speed)
    if speed is not None and not problem:
        sample.update(ego_speed=speed, speed_source='ego_pose')
    else:
        if problem:
            reasons.append(f'ego_pose {problem}')
        sample.update(ego_speed=default_speed, speed_source='default')
    sample['speed_fallback'] = '; '.join(reasons)
