"""tools/train.py on the Bench2Drive demo clip with its demo config, then
tools/export_encoder.py --target uniad-tiny-b2d and
tools/check_downstream.py against Bench2DriveZoo's UniAD-Tiny config.

The demo config is UniAD-Tiny's model (grid, backbone, FPN, encoder) on
images scaled 0.25; one CPU iteration takes about 40 s on 2 cores, so the
test trains the clip's 3 iterations and validates on 1 frame.
"""
import math
import os
import os.path as osp
import re
import subprocess
import sys

import torch

from tests.b2d_fixtures import b2d_demo  # noqa: F401
from tests.conftest import PROJECT_ROOT
from tests.test_transfer.test_b2d_targets import (UNIAD_STAGE1,
                                                  uniad_tiny_b2d_keys,
                                                  write_bench2drivezoo)

CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver',
                  'paver_uniad-tiny_1xb1-1e_b2d-demo.py')


def _run(cmd: list, ok: bool = True) -> str:
    proc = subprocess.run(
        cmd,
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        env={
            **os.environ, 'PYTHONPATH': PROJECT_ROOT
        })
    out = proc.stdout + proc.stderr
    assert (proc.returncode == 0) == ok, out[-4000:]
    return out


def test_b2d_demo_trains_exports_and_checks(b2d_demo, tmp_path):  # noqa
    work = str(tmp_path / 'work')
    opts = []
    for loader, ann in (('train_dataloader', b2d_demo['infos_train']),
                        ('val_dataloader', b2d_demo['infos_val'])):
        opts += [
            f'{loader}.dataset.data_root={b2d_demo["root"]}',
            f'{loader}.dataset.ann_file={ann}'
        ]
    out = _run([
        sys.executable, 'tools/train.py', CONFIG, '--work-dir', work,
        '--cfg-options', *opts, 'val_dataloader.dataset.indices=1',
        'custom_hooks=[]'
    ])
    losses = [
        float(v) for v in re.findall(r'Epoch\(train\).*? loss: ([^ ]+)', out)
    ]
    assert len(losses) == 3, out[-3000:]  # the clip's 3 frames, batch 1
    assert all(math.isfinite(v) and 0 < v < 10 for v in losses), losses
    assert 'paver/risk_bce' in out  # the end-of-epoch validation ran
    ckpt = osp.join(work, 'epoch_1.pth')
    state = torch.load(ckpt, map_location='cpu', weights_only=False)
    assert state['meta']['iter'] == 3
    assert state['state_dict']['pts_bbox_head.bev_embedding.weight'].shape == (
        10000, 256)

    encoder = str(tmp_path / 'encoder.pth')
    _run([
        sys.executable, 'tools/export_encoder.py', ckpt, '--out', encoder,
        '--target', 'uniad-tiny-b2d'
    ])
    export = torch.load(encoder, weights_only=True)
    assert {k: tuple(v.shape)
            for k, v in export['state_dict'].items()} == uniad_tiny_b2d_keys()
    meta = export['meta']
    assert meta['target'] == 'uniad-tiny-b2d'
    assert meta['contract']['point_cloud_range'] == [
        -51.2, -51.2, -5.0, 51.2, 51.2, 3.0
    ]
    # The demo's one reduction (0.25 instead of the full 1600 x 900) is
    # the only difference from Bench2DriveZoo's config.
    assert meta['contract_check']['mismatched'] == [
        'img_scale', 'img_padded_size'
    ]
    assert meta['contract_check']['unknown'] == []

    zoo = write_bench2drivezoo(tmp_path / 'Bench2DriveZoo')
    out = _run([
        sys.executable, 'tools/check_downstream.py', encoder, zoo[UNIAD_STAGE1]
    ],
               ok=False)
    assert 'all 421 encoder tensors fit (uniad-tiny-b2d)' in out
    assert re.findall(r'MISMATCH  : (\w+)',
                      out) == ['img_scale', 'img_padded_size']
