"""tools/train.py, tools/test.py and tools/dist_train.sh on the demo scene.

The demo config at a reduced image size (VAD-Tiny's model, 1600 x 900 scaled
by 0.1) keeps one step of the full ResNet-50 + BEVFormer encoder cheap.
"""
import os
import os.path as osp
import re
import subprocess
import sys
import time

import pytest
import torch

from tests.conftest import PROJECT_ROOT

CONFIG = osp.join(PROJECT_ROOT, 'configs', 'paver',
                  'paver_vad-tiny_1xb1-1e_paver-demo.py')


def _options(demo: dict, num_samples: int) -> list:
    opts = []
    for loader, ann in (('train_dataloader',
                         demo['infos']), ('val_dataloader', demo['infos_val']),
                        ('test_dataloader', demo['infos_val'])):
        opts += [
            f'{loader}.dataset.data_root={demo["root"]}',
            f'{loader}.dataset.ann_file={ann}',
            f'{loader}.dataset.indices={num_samples}',
            f'{loader}.dataset.pipeline.1.scale=0.1'
        ]
    return ['--cfg-options', *opts, 'custom_hooks=[]']


def _run(cmd: list, cwd: str, **env) -> str:
    proc = subprocess.run(
        cmd,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
        env={
            **os.environ, 'PYTHONPATH': PROJECT_ROOT,
            **env
        })
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out


def _losses(log: str) -> list:
    return [float(v) for v in re.findall(r'loss_risk: ([0-9.naife+-]+)', log)]


def test_train_then_test(demo_scene, tmp_path):
    work = str(tmp_path / 'work')
    out = _run([
        sys.executable, 'tools/train.py', CONFIG, '--work-dir', work,
        *_options(demo_scene, 2)
    ], PROJECT_ROOT)
    losses = _losses(out)
    assert len(losses) == 2 and all(torch.isfinite(torch.tensor(losses)))
    ckpt = osp.join(work, 'epoch_1.pth')
    assert osp.isfile(ckpt)
    state = torch.load(ckpt, map_location='cpu', weights_only=False)
    assert state['meta']['iter'] == 2
    assert any(k.startswith('paver_head.') for k in state['state_dict'])
    # The end-of-epoch validation ran the metric.
    assert 'paver/risk_bce' in out
    out = _run([
        sys.executable, 'tools/test.py', CONFIG, ckpt, '--work-dir',
        str(tmp_path / 'test'), *_options(demo_scene, 2)
    ], PROJECT_ROOT)
    risk_bce = float(re.search(r'paver/risk_bce: ([0-9.]+)', out).group(1))
    assert 0 < risk_bce < 10
    # An encoder-only export does not "evaluate" with a random head.
    export = str(tmp_path / 'encoder.pth')
    _run([
        sys.executable, 'tools/export_encoder.py', ckpt, '--out', export,
        '--target', 'vad-tiny'
    ], PROJECT_ROOT)
    proc = subprocess.run([
        sys.executable, 'tools/test.py', CONFIG, export, '--work-dir',
        str(tmp_path / 'test2'), *_options(demo_scene, 2)
    ],
                          cwd=PROJECT_ROOT,
                          capture_output=True,
                          text=True,
                          timeout=900,
                          env={
                              **os.environ, 'PYTHONPATH': PROJECT_ROOT
                          })
    assert proc.returncode != 0
    assert 'encoder export' in proc.stderr and 'paver_head.' in proc.stderr
    assert 'paver/risk_bce' not in proc.stdout + proc.stderr


def test_missing_config_and_checkpoint_are_named(tmp_path):
    proc = subprocess.run(
        [sys.executable, 'tools/test.py', CONFIG,
         str(tmp_path / 'no.pth')],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=300)
    assert proc.returncode != 0 and 'checkpoint not found' in proc.stderr
    assert str(tmp_path / 'no.pth') in proc.stderr


def _first_iteration(log: str) -> tuple:
    """(loss_risk, loss_unknown) logged for the first training iteration."""
    line = next(ln for ln in log.splitlines() if 'Epoch(train) [1][' in ln)
    risk = float(re.search(r'loss_risk: ([0-9.]+)', line).group(1))
    unknown = float(re.search(r'loss_unknown: ([0-9.]+)', line).group(1))
    return risk, unknown


@pytest.mark.skipif(
    torch.cuda.is_available(), reason='checks the CPU (gloo) path')
def test_two_gloo_processes_match_one_process(demo_scene, tmp_path):
    """dist_train.sh with 2 CPU processes x 1 sample logs the first-iteration
    loss of one process with 2 samples. Unperturbed actions, so the targets
    do not depend on the rank, and no dropout, whose masks each process
    draws for itself."""
    layer = 'model.pts_bbox_head.transformer.encoder.transformerlayers'
    same = [
        *_options(demo_scene, 2),
        'train_dataloader.dataset.pipeline.4.test_mode=True',
        'train_cfg.val_interval=10', f'{layer}.ffn_dropout=0.0',
        f'{layer}.attn_cfgs.0.dropout=0.0', f'{layer}.attn_cfgs.1.dropout=0.0'
    ]
    single = _run([
        sys.executable, 'tools/train.py', CONFIG, '--work-dir',
        str(tmp_path / 'one'), *same, 'train_dataloader.batch_size=2'
    ], PROJECT_ROOT)
    work = str(tmp_path / 'dist')
    dist = _run([
        'bash', 'tools/dist_train.sh', CONFIG, '2', '--work-dir', work, *same
    ],
                PROJECT_ROOT,
                PYTHON=sys.executable,
                PORT='29731',
                OMP_NUM_THREADS='1')
    assert 'Distributed training: True' in dist
    assert 'GPU number: 2' in dist  # mmengine's name for the world size
    assert osp.isfile(osp.join(work, 'epoch_1.pth'))
    one, two = _first_iteration(single), _first_iteration(dist)
    # The log prints 4 decimals.
    assert one == pytest.approx(two, abs=1.5e-4), (one, two)
    assert one[0] > 0 and one[1] > 0


def _lrs(log: str) -> dict:
    """Iteration -> logged lr, from 'Epoch(train) [e][i/n] ... lr: x' lines."""
    out = {}
    for epoch, i, n, lr in re.findall(
            r'Epoch\(train\) \[(\d+)\]\[\s*(\d+)/(\d+)\].*? lr: ([0-9.e+-]+)',
            log):
        out[(int(epoch) - 1) * int(n) + int(i)] = float(lr)
    return out


def test_resume_after_kill_continues_the_schedule(demo_scene, tmp_path):
    """Kill training after its first checkpoint, rerun with --resume: it
    continues at that checkpoint's iteration with the uninterrupted lr."""
    opts = [
        *_options(demo_scene, 2), 'train_cfg.max_epochs=2',
        'train_cfg.val_interval=10', 'param_scheduler.1.end=2',
        'param_scheduler.1.T_max=2'
    ]
    cmd = [sys.executable, 'tools/train.py', CONFIG]
    reference = _lrs(
        _run(cmd + ['--work-dir', str(tmp_path / 'ref'), *opts], PROJECT_ROOT))
    assert sorted(reference) == [1, 2, 3, 4]

    work = tmp_path / 'killed'
    proc = subprocess.Popen(
        cmd + ['--work-dir', str(work), *opts],
        cwd=PROJECT_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={
            **os.environ, 'PYTHONPATH': PROJECT_ROOT
        })
    try:
        deadline = time.time() + 600
        while not (work / 'last_checkpoint').is_file() and proc.poll() is None:
            assert time.time() < deadline, 'no checkpoint within 10 minutes'
            time.sleep(0.5)
    finally:
        proc.kill()
        proc.wait()
    assert not (work /
                'epoch_2.pth').exists(), 'killed too late to test a resume'
    out = _run(cmd + ['--work-dir', str(work), '--resume', *opts],
               PROJECT_ROOT)
    assert 'resumed epoch: 1, iter: 2' in out
    resumed = _lrs(out)
    assert sorted(resumed) == [3, 4]
    for it in (3, 4):
        assert resumed[it] == pytest.approx(reference[it], rel=1e-4)
    assert (work / 'epoch_2.pth').is_file()


def test_mid_epoch_resume_sees_the_same_batches_and_targets(
        demo_scene, tmp_path):
    """Checkpoints by iteration, kill -9 after one, --resume: the resumed
    run continues the epoch with exactly the batches and training-mode
    targets (perturbed actions) the uninterrupted run had, and stops where
    it stops."""
    cfg = tmp_path / 'record.py'
    cfg.write_text(
        f"_base_ = [{CONFIG!r}]\n"
        "custom_imports = dict(imports=_base_.custom_imports['imports'] + "
        "['tests.test_tools._batch_recorder'], allow_failed_imports=False)\n"
        "custom_hooks = [dict(type='PaverBatchRecorderHook')]\n"
        "default_hooks = dict(checkpoint=dict(by_epoch=False, interval=1))\n")
    opts = _options(demo_scene, 3)[:-1]  # keep the recorder hook
    cmd = [sys.executable, 'tools/train.py', str(cfg)]
    _run(cmd + ['--work-dir', str(tmp_path / 'ref'), *opts], PROJECT_ROOT)
    reference = _records(tmp_path / 'ref')
    assert [r['iter'] for r in reference] == [1, 2, 3]
    assert len({r['action_centers'] for r in reference}) == 3

    work = tmp_path / 'killed'
    proc = subprocess.Popen(
        cmd + ['--work-dir', str(work), *opts],
        cwd=PROJECT_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={
            **os.environ, 'PYTHONPATH': PROJECT_ROOT
        })
    try:
        deadline = time.time() + 600
        while not (work / 'last_checkpoint').is_file() and proc.poll() is None:
            assert time.time() < deadline, 'no checkpoint within 10 minutes'
            time.sleep(0.2)
    finally:
        proc.kill()  # SIGKILL
        proc.wait()
    last = (work / 'last_checkpoint').read_text().strip()
    done = int(re.search(r'iter_(\d+)\.pth', last).group(1))
    assert done < 3, 'killed too late to test a mid-epoch resume'
    (work / 'batches.jsonl').unlink()
    out = _run(cmd + ['--work-dir', str(work), '--resume', *opts],
               PROJECT_ROOT)
    assert f'resumed epoch: 0, iter: {done}' in out
    resumed = _records(work)
    assert resumed == reference[done:]
    assert (work / 'iter_3.pth').is_file()
    assert not (work / 'iter_4.pth').exists()


def _records(work) -> list:
    import json
    with open(osp.join(str(work), 'batches.jsonl')) as f:
        return [json.loads(line) for line in f]
