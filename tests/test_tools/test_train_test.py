"""tools/train.py, tools/test.py and tools/dist_train.sh on the demo scene.

The demo config at a reduced image size (VAD-Tiny's model, 1600 x 900 scaled
by 0.1) keeps one step of the full ResNet-50 + BEVFormer encoder cheap.
"""
import glob
import os
import os.path as osp
import re
import subprocess
import sys

import pytest
import torch

from tests.conftest import PROJECT_ROOT

CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver', 'paver_vad-tiny_1xb1-1e_paver-demo.py')


def _options(demo: dict, num_samples: int) -> list:
    opts = []
    for loader, ann in (('train_dataloader', demo['infos']),
                        ('val_dataloader', demo['infos_val']),
                        ('test_dataloader', demo['infos_val'])):
        opts += [f'{loader}.dataset.data_root={demo["root"]}',
                 f'{loader}.dataset.ann_file={ann}',
                 f'{loader}.dataset.indices={num_samples}',
                 f'{loader}.dataset.pipeline.1.scale=0.1']
    return ['--cfg-options', *opts, 'custom_hooks=[]']


def _run(cmd: list, cwd: str, **env) -> str:
    proc = subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=900,
        env={**os.environ, 'PYTHONPATH': PROJECT_ROOT, **env})
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out


def _losses(log: str) -> list:
    return [float(v) for v in re.findall(r'loss_risk: ([0-9.naife+-]+)', log)]


def test_train_then_test(demo_scene, tmp_path):
    work = str(tmp_path / 'work')
    out = _run([sys.executable, 'tools/train.py', CONFIG, '--work-dir', work,
                *_options(demo_scene, 2)], PROJECT_ROOT)
    losses = _losses(out)
    assert len(losses) == 2 and all(torch.isfinite(torch.tensor(losses)))
    ckpt = osp.join(work, 'epoch_1.pth')
    assert osp.isfile(ckpt)
    state = torch.load(ckpt, map_location='cpu', weights_only=False)
    assert state['meta']['iter'] == 2
    assert any(k.startswith('paver_head.') for k in state['state_dict'])
    # The end-of-epoch validation ran the metric.
    assert 'paver/risk_bce' in out
    out = _run([sys.executable, 'tools/test.py', CONFIG, ckpt, '--work-dir',
                str(tmp_path / 'test'), *_options(demo_scene, 2)], PROJECT_ROOT)
    risk_bce = float(re.search(r'paver/risk_bce: ([0-9.]+)', out).group(1))
    assert 0 < risk_bce < 10
    # --resume with no value picks up the last checkpoint of the work dir.
    out = _run([sys.executable, 'tools/train.py', CONFIG, '--work-dir', work, '--resume',
                *_options(demo_scene, 2), 'train_cfg.max_epochs=2'], PROJECT_ROOT)
    assert 'resumed epoch: 1, iter: 2' in out
    assert osp.isfile(osp.join(work, 'epoch_2.pth'))


def test_missing_config_and_checkpoint_are_named(tmp_path):
    proc = subprocess.run([sys.executable, 'tools/test.py', CONFIG, str(tmp_path / 'no.pth')],
                          cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and 'checkpoint not found' in proc.stderr
    assert str(tmp_path / 'no.pth') in proc.stderr


@pytest.mark.skipif(torch.cuda.is_available(), reason='checks the CPU (gloo) path')
def test_dist_train_two_cpu_processes(demo_scene, tmp_path):
    work = str(tmp_path / 'dist')
    out = _run(['bash', 'tools/dist_train.sh', CONFIG, '2', '--work-dir', work,
                *_options(demo_scene, 2)], PROJECT_ROOT,
               PYTHON=sys.executable, PORT='29731', OMP_NUM_THREADS='1')
    assert 'Distributed training: True' in out
    assert 'GPU number: 2' in out  # mmengine's name for the world size
    # 2 samples over 2 ranks: one iteration per epoch.
    assert len(_losses(out)) == 1
    assert osp.isfile(osp.join(work, 'epoch_1.pth'))
    assert glob.glob(osp.join(work, '*', '*.log'))
