"""Synthetic PAVER checkpoints for the export/inspect/loader tests, and
the transfer tools run in this process or in a fresh interpreter.

The encoder tensors follow ``expected_keys`` of a target's spec (the real
VAD-Tiny/Base shapes), filled with seeded noise; the file has the
mmengine Runner layout (``meta``, ``state_dict`` with DDP's ``module.``
prefix, ``optimizer``, ``param_schedulers``, ``message_hub``).
"""
import io
import os.path as osp
import subprocess
import sys
from collections import OrderedDict
from contextlib import redirect_stderr, redirect_stdout
from types import SimpleNamespace
from typing import Dict, Optional

import torch

from projects.paver.transfer import TARGETS, expected_keys
from tests.conftest import PROJECT_ROOT, load_tool

# A few tensors of the 10K PAVER head: never part of an export.
PAVER_HEAD = OrderedDict([
    ('paver_head.mask_token', (1, 256, 1, 1)),
    ('paver_head.projector.weight', (16, 256, 1, 1)),
    ('paver_head.projector.bias', (16, )),
    ('paver_head.mlp.0.weight', (256, 20)),
])

CONFIG_STEM = 'paver_vad-tiny_4xb4-cosine-20e_nus'
CFG_TEXT = ("model = dict(type='PaverPretrainDetector', data_preprocessor="
            "dict(type='Det3DDataPreprocessor', mean=[103.53, 116.28, "
            "123.675], std=[1.0, 1.0, 1.0], bgr_to_rgb=False))\n")


def encoder_state_dict(target: str, seed: int = 0) -> 'OrderedDict':
    """Encoder tensors of ``target`` with seeded values (BN statistics not
    at their defaults, so a skipped buffer would show)."""
    g = torch.Generator().manual_seed(seed)
    out = OrderedDict()
    for k, shape in expected_keys(TARGETS[target].spec).items():
        if k.endswith('num_batches_tracked'):
            out[k] = torch.tensor(1000 + seed, dtype=torch.long)
        elif k.endswith('running_var'):
            out[k] = torch.rand(shape, generator=g) + 0.5
        else:
            out[k] = torch.randn(shape, generator=g)
    return out


def paver_checkpoint(state_dict: Dict[str, torch.Tensor],
                     with_head: bool = True,
                     ddp: bool = True,
                     meta: Optional[dict] = None) -> dict:
    """mmengine Runner layout around ``state_dict`` (+ PAVER head)."""
    from mmengine.logging import MessageHub
    sd = OrderedDict(state_dict)
    if with_head:
        g = torch.Generator().manual_seed(123)
        for k, shape in PAVER_HEAD.items():
            sd[k] = torch.randn(shape, generator=g)
    if ddp:
        sd = OrderedDict((f'module.{k}', v) for k, v in sd.items())
    hub = MessageHub.get_instance('paver_test_export')
    hub.update_scalar('train/loss', 0.5)
    return dict(
        meta=dict(
            epoch=2,
            iter=3518,
            experiment_name=f'{CONFIG_STEM}_20250101_120000',
            cfg=CFG_TEXT,
            seed=0,
            **(meta or {})),
        state_dict=sd,
        optimizer=dict(
            state={0: dict(step=torch.tensor(3.0))},
            param_groups=[dict(lr=5e-5, params=[0])]),
        param_schedulers=[dict(last_epoch=2)],
        message_hub=hub.state_dict())


def run_tool(name: str, *argv: str) -> SimpleNamespace:
    """``tools/<name>.py``'s ``main(argv)`` in this process: its exit code
    and what it printed, as ``subprocess.run`` gives them."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = load_tool(name).main(list(argv))
        except SystemExit as e:  # argparse
            code = e.code
    return SimpleNamespace(
        returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def run_fresh(name: str, *argv: str) -> subprocess.CompletedProcess:
    """``python tools/<name>.py ARGV`` in a fresh interpreter, as a user
    runs it (import-time faults show here only)."""
    return subprocess.run(
        [sys.executable,
         osp.join(PROJECT_ROOT, 'tools', f'{name}.py'), *argv],
        capture_output=True,
        text=True,
        cwd=PROJECT_ROOT,
        timeout=300)
