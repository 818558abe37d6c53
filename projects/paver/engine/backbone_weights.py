"""Fail before training when a config's ImageNet weights cannot be loaded.

The nuScenes configs start the image backbone from ``torchvision://resnet50``
(as VAD does). mmengine resolves that name through torchvision, so without a
loadable torchvision the Runner would build everything and then fail inside
``init_weights``. :func:`torchvision_weights_problem` finds every
``torchvision://`` (or legacy ``modelzoo://``) checkpoint in a config's model
and, when torchvision cannot be used, returns advice naming the config key
and the local file to point it at instead.

The checks need neither torchvision nor a built model: they read the
config only.
"""
import os.path as osp
from typing import Any, Callable, List, Mapping, Optional, Tuple

TORCHVISION_PREFIXES: Tuple[str, ...] = ('torchvision://', 'modelzoo://')
#: The GPU set-up and its pinned torchvision (the build paired with torch
#: 2.13.0; it does not load on the CPU torch build).
GPU_SETUP = 'FORCE_CUDA=1 bash tools/setup_env.sh'
GPU_REQUIREMENTS = ('requirements/gpu.txt: torchvision==0.28.0, the build '
                    'paired with torch 2.13.0')


def torchvision_checkpoints(model_cfg: Any,
                            prefix: str = 'model') -> List[Tuple[str, str]]:
    """Every ``torchvision://`` checkpoint named in a model config.

    Looks at ``checkpoint`` entries of ``init_cfg`` dicts (``init_cfg`` may be
    a dict or a list of them) and at mmdet's legacy ``pretrained`` strings, at
    any depth.

    Args:
        model_cfg (Any): The config's ``model`` (dicts, lists, scalars).
        prefix (str): Key path of ``model_cfg`` in the config.

    Returns:
        list[tuple[str, str]]: ``(key path, checkpoint)`` pairs, e.g.
        ``('model.img_backbone.init_cfg.checkpoint',
        'torchvision://resnet50')``; list items are indexed as mmengine's
        ``--cfg-options`` accepts them (``init_cfg.0.checkpoint``).
    """
    found: List[Tuple[str, str]] = []

    def visit(node: Any, path: str) -> None:
        if isinstance(node, Mapping):
            for key, value in node.items():
                sub = f'{path}.{key}'
                if key in ('checkpoint', 'pretrained') and isinstance(
                        value, str) and value.startswith(TORCHVISION_PREFIXES):
                    found.append((sub, value))
                else:
                    visit(value, sub)
        elif isinstance(node, (list, tuple)):
            for i, value in enumerate(node):
                visit(value, f'{path}.{i}')

    visit(model_cfg, prefix)
    return found


def torchvision_error() -> Optional[str]:
    """Why torchvision's model weights cannot be resolved here, or None.

    mmengine's ``torchvision://`` loader imports ``torchvision.models`` and
    lists every model's weights; a torchvision built for another torch fails
    on import (e.g. ``operator torchvision::nms does not exist``).
    """
    try:
        import torchvision.models
        torchvision.models.get_model_weights('resnet50')
    except Exception as e:  # noqa: BLE001 - any failure means unusable
        return f'{type(e).__name__}: {e}'
    return None


def _weights_url(checkpoint: str) -> Optional[str]:
    """Download URL of a ``torchvision://name`` checkpoint, read from
    mmengine's own table (no torchvision needed)."""
    name = checkpoint.split('://', 1)[1]
    try:
        import mmengine
        table = mmengine.load(
            osp.join(mmengine.__path__[0], 'hub', 'torchvision_0.12.json'))
    except Exception:  # noqa: BLE001 - the URL is only a hint
        return None
    return table.get(name)


def torchvision_weights_problem(
        cfg: Mapping,
        config_path: Optional[str] = None,
        probe: Callable[[],
                        Optional[str]] = torchvision_error) -> Optional[str]:
    """Advice when ``cfg`` needs torchvision's weights and cannot get them.

    Args:
        cfg (Mapping): A loaded config (``mmengine.Config`` or dict) with a
            ``model`` entry.
        config_path (str, optional): Config file, named in the message.
        probe (Callable): Returns why torchvision is unusable, or None
            (default :func:`torchvision_error`; tests substitute it).

    Returns:
        str | None: None when no ``torchvision://`` checkpoint is configured
        or torchvision works; else a message naming each config key, the
        error, the GPU set-up and the ``--cfg-options`` that points the key at
        a local file.
    """
    wanted = torchvision_checkpoints(cfg.get('model', {}))
    if not wanted:
        return None
    error = probe()
    if error is None:
        return None
    where = f'{config_path} ' if config_path else 'the config '
    lines = [
        f'{where}starts weights from torchvision, which cannot be used here '
        f'({error}):'
    ]
    lines += [f'  {key} = {checkpoint!r}' for key, checkpoint in wanted]
    lines.append(f'Either install torchvision (on a GPU machine {GPU_SETUP} '
                 f'installs {GPU_REQUIREMENTS}), or download the weights and '
                 'point the config at the local file:')
    for key, checkpoint in wanted:
        url = _weights_url(checkpoint)
        name = checkpoint.split('://', 1)[1]
        local = osp.basename(url) if url else f'{name}.pth'
        if url:
            lines.append(f'  {url}')
        lines.append(f'  --cfg-options {key}=/path/to/{local}')
    return '\n'.join(lines)


def check_torchvision_weights(
        cfg: Mapping,
        config_path: Optional[str] = None,
        probe: Callable[[], Optional[str]] = torchvision_error) -> None:
    """Raise ``RuntimeError`` with :func:`torchvision_weights_problem`'s
    advice, if any."""
    problem = torchvision_weights_problem(cfg, config_path, probe)
    if problem:
        raise RuntimeError(problem)
