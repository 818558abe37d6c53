"""tools/train.py fails before building the Runner when a config's
``torchvision://`` ImageNet weights cannot be resolved, and says how to point
the backbone at a local file instead."""
import copy
import os.path as osp

import pytest
from mmengine.config import Config

from projects.paver.engine.backbone_weights import (
    check_torchvision_weights, torchvision_checkpoints, torchvision_error,
    torchvision_weights_problem)
from tests.conftest import load_tool

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
NUS_CONFIG = osp.join(ROOT, 'configs', 'paver',
                      'paver_vad-tiny_4xb4-cosine-20e_nus.py')
DEMO_CONFIG = osp.join(ROOT, 'configs', 'paver',
                       'paver_vad-tiny_1xb1-1e_paver-demo.py')
KEY = 'model.img_backbone.init_cfg.checkpoint'
TORCHVISION_MISSING = torchvision_error() is not None


def _unavailable() -> str:
    return "ModuleNotFoundError: No module named 'torchvision'"


def _available() -> None:
    return None


@pytest.fixture(scope='module')
def nus_cfg() -> Config:
    return Config.fromfile(NUS_CONFIG, import_custom_modules=False)


def test_finds_the_backbone_key_of_the_nuscenes_config(nus_cfg):
    assert torchvision_checkpoints(nus_cfg.model) == [
        (KEY, 'torchvision://resnet50')
    ]


def test_finds_list_init_cfgs_and_legacy_pretrained():
    model = dict(
        a=dict(init_cfg=[
            dict(type='Kaiming', layer='Conv2d'),
            dict(type='Pretrained', checkpoint='modelzoo://resnet18')
        ]),
        b=dict(pretrained='torchvision://resnet101'),
        c=dict(init_cfg=dict(type='Pretrained', checkpoint='/x/r50.pth')))
    assert torchvision_checkpoints(model) == [
        ('model.a.init_cfg.1.checkpoint', 'modelzoo://resnet18'),
        ('model.b.pretrained', 'torchvision://resnet101')
    ]


def test_advice_names_the_key_the_file_and_the_gpu_setup(nus_cfg):
    msg = torchvision_weights_problem(nus_cfg, NUS_CONFIG, _unavailable)
    assert msg is not None
    assert NUS_CONFIG in msg and "No module named 'torchvision'" in msg
    assert f"{KEY} = 'torchvision://resnet50'" in msg
    assert 'https://download.pytorch.org/models/resnet50-0676ba61.pth' in msg
    assert f'--cfg-options {KEY}=/path/to/resnet50-0676ba61.pth' in msg
    assert 'FORCE_CUDA=1 bash tools/setup_env.sh' in msg
    assert 'torchvision==0.28.0' in msg
    with pytest.raises(RuntimeError, match='resnet50-0676ba61.pth'):
        check_torchvision_weights(nus_cfg, NUS_CONFIG, _unavailable)


def test_a_local_checkpoint_or_a_working_torchvision_passes(nus_cfg, tmp_path):
    cfg = copy.deepcopy(nus_cfg)
    assert torchvision_weights_problem(cfg, NUS_CONFIG, _available) is None
    cfg.merge_from_dict({KEY: str(tmp_path / 'resnet50-0676ba61.pth')})
    assert torchvision_checkpoints(cfg.model) == []
    assert torchvision_weights_problem(cfg, NUS_CONFIG, _unavailable) is None
    check_torchvision_weights(cfg, NUS_CONFIG, _unavailable)


def test_the_demo_config_needs_no_torchvision():
    cfg = Config.fromfile(DEMO_CONFIG, import_custom_modules=False)
    assert torchvision_checkpoints(cfg.model) == []
    assert torchvision_weights_problem(cfg, DEMO_CONFIG, _unavailable) is None


@pytest.mark.skipif(
    not TORCHVISION_MISSING, reason='torchvision loads here (GPU set-up)')
def test_train_fails_before_building_the_runner(tmp_path):
    work_dir = tmp_path / 'work'
    with pytest.raises(SystemExit) as exit_info:
        load_tool('train').main([NUS_CONFIG, '--work-dir', str(work_dir)])
    # A message as the exit status: the interpreter prints it and exits 1.
    assert f'--cfg-options {KEY}=/path/to/resnet50-0676ba61.pth' in str(
        exit_info.value.code)
    # The Runner creates the work dir first thing: it was never built.
    assert not work_dir.exists()
