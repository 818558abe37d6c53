"""Config loading for the tools: ``tools/train.py`` and ``tools/test.py``
(:func:`load_cfg`), the analysis tools and the benchmarks."""
import os.path as osp
from typing import Optional

import torch
import torch.distributed as dist
from mmengine.config import Config

from projects.paver.transfer import allow_runner_checkpoints


def load_config(config: str, cfg_options: Optional[dict] = None) -> Config:
    """Read a config file and apply ``--cfg-options`` overrides.

    Raises:
        FileNotFoundError: naming the config.
    """
    if not osp.isfile(config):
        raise FileNotFoundError(f'config not found: {config}')
    cfg = Config.fromfile(config)
    if cfg_options:
        cfg.merge_from_dict(cfg_options)
    return cfg


def load_cfg(config: str, work_dir: Optional[str], cfg_options: Optional[dict],
             launcher: str) -> Config:
    """A config with the command-line options both entry points share.

    Args:
        config (str): Config file.
        work_dir (str, optional): ``--work-dir``; default
            ``work_dirs/<config name>``.
        cfg_options (dict, optional): ``--cfg-options`` overrides (a
            ``launcher`` among them wins over ``launcher``).
        launcher (str): ``none``, ``pytorch``, ``slurm`` or ``mpi``.

    Returns:
        Config: With ``launcher`` and ``work_dir`` set; on machines without
        CUDA the distributed backend is gloo (and, with the pytorch
        launcher, its process group started), so the same launch runs as
        CPU processes.

    Raises:
        FileNotFoundError: naming the config.
    """
    cfg = load_config(config, {'launcher': launcher, **(cfg_options or {})})
    cfg.work_dir = work_dir or cfg.get('work_dir') or osp.join(
        'work_dirs',
        osp.splitext(osp.basename(config))[0])
    # Resume, load_from and testing read full Runner checkpoints, which
    # torch >= 2.6's default weights_only load refuses.
    allow_runner_checkpoints()
    if not torch.cuda.is_available():
        # NCCL needs GPUs; gloo lets the same launch run on CPU processes.
        cfg.setdefault('env_cfg', {}).setdefault('dist_cfg',
                                                 {})['backend'] = 'gloo'
        if launcher == 'pytorch':
            start_cpu_process_group(cfg)
    return cfg


def import_registries(cfg: Config) -> Config:
    """Import the config's ``custom_imports`` and set its default registry
    scope, as mmengine's Runner does before it builds anything; returns
    ``cfg``."""
    from mmengine.registry import init_default_scope
    from mmengine.utils import import_modules_from_strings
    if cfg.get('custom_imports'):
        import_modules_from_strings(**cfg.custom_imports)
    init_default_scope(cfg.get('default_scope', 'mmdet3d'))
    return cfg


def start_cpu_process_group(cfg: Config) -> None:
    """Distributed runs on CPU-only machines.

    mmengine's pytorch launcher calls ``torch.cuda.set_device`` and wraps the
    model in DDP with ``device_ids=[LOCAL_RANK]``; both fail without CUDA. So
    the gloo group is started here (the Runner then skips its own start) and
    DDP gets no device ids.
    """
    if not dist.is_initialized():
        dist.init_process_group(backend='gloo')
    wrapper = cfg.get('model_wrapper_cfg') or dict(
        type='MMDistributedDataParallel',
        broadcast_buffers=False,
        find_unused_parameters=cfg.get('find_unused_parameters', False))
    wrapper['device_ids'] = None
    cfg.model_wrapper_cfg = wrapper
