"""The export is byte-identical to the one before the transfer package.

``fixtures/export_digests.json`` holds the sha256 of every exported tensor as
``tools/export_encoder.py`` wrote it at commit 88b2ff0 (the code path
before ``projects.paver.transfer`` existed), for two seeded sources per
target:

* ``model``: the model of the target's config built after
  ``torch.manual_seed(0)`` and ``init_weights()`` (ImageNet
  initialisation off), saved as a Runner checkpoint by
  ``paver_checkpoint``; one digest per tensor, in export order.
* ``synthetic``: ``encoder_state_dict(target, seed=0)``, which depends on
  no model code; one digest over the ordered ``[key, digest]`` list.

They were produced by a one-off script that ran exactly these sources
through the old ``build_export`` (loaded from a snapshot of that commit).
The digest of a tensor is :func:`projects.paver.transfer.tensor_sha256`.
"""
import hashlib
import json
import os.path as osp

import pytest
import torch

from projects.paver.transfer import build_export, tensor_sha256
from tests.test_transfer._checkpoints import (encoder_state_dict,
                                              paver_checkpoint)

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
with open(osp.join(osp.dirname(__file__), 'fixtures',
                   'export_digests.json')) as f:
    DIGESTS = json.load(f)


def _export_digests(state_dict, target, tmp_path):
    src = str(tmp_path / f'{target}.pth')
    torch.save(paver_checkpoint(state_dict, with_head=False), src)
    result = build_export(src, target)
    return [[k, tensor_sha256(v)] for k, v in result['state_dict'].items()]


def _seeded_model_state_dict(config: str):
    from mmengine import Config

    from mmdet3d.registry import MODELS
    from mmdet3d.utils import register_all_modules
    register_all_modules(init_default_scope=True)
    import projects.paver.datasets  # noqa: F401
    import projects.paver.models  # noqa: F401
    cfg = Config.fromfile(osp.join(ROOT, config))
    cfg.model.img_backbone.init_cfg = None  # no ImageNet download
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    return model.state_dict()


@pytest.mark.parametrize('target', ['vad-tiny', 'vad-base'])
def test_synthetic_source_exports_to_the_recorded_tensors(target, tmp_path):
    recorded = DIGESTS['synthetic'][target]
    got = _export_digests(
        encoder_state_dict(target, recorded['seed']), target, tmp_path)
    assert len(got) == recorded['num_tensors']
    assert hashlib.sha256(
        json.dumps(got).encode()).hexdigest() == recorded['sha256']


@pytest.mark.parametrize('target', ['vad-tiny', 'vad-base'])
def test_seeded_model_exports_to_the_recorded_tensors(target, tmp_path):
    recorded = DIGESTS['model'][target]
    sd = _seeded_model_state_dict(recorded['config'])
    got = _export_digests(sd, target, tmp_path)
    want = recorded['tensors']
    assert [k for k, _ in got] == [k for k, _ in want]
    differ = [k for (k, a), (_, b) in zip(got, want) if a != b]
    assert not differ, (
        f'{len(differ)} of {len(want)} exported tensors differ from the '
        f'recorded export, e.g. {differ[:5]}')
