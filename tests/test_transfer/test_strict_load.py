"""Evaluation loads strictly: a checkpoint of another model, an encoder
export, or NaN weights are refused with the keys named."""
import pytest
import torch
from torch import nn

from projects.paver.transfer import EXPORT_FORMAT
from projects.paver.transfer.strict_load import (CheckpointMismatchError,
                                                 check_checkpoint_fits)


class _Model(nn.Module):
    """Names like PAVER's: an encoder part and a PAVER head."""

    def __init__(self, bev: int = 100) -> None:
        super().__init__()
        self.pts_bbox_head = nn.Module()
        self.pts_bbox_head.bev_embedding = nn.Embedding(bev, 4)
        self.paver_head = nn.Linear(4, 2)


def _save(tmp_path, state_dict, name='ckpt.pth', **extra):
    path = str(tmp_path / name)
    torch.save(dict(state_dict=state_dict, **extra), path)
    return path


def test_matching_checkpoint_passes(tmp_path):
    model = _Model()
    path = _save(tmp_path, model.state_dict())
    assert check_checkpoint_fits(model, path) == dict(num_tensors=3)


def test_other_size_is_refused_with_the_mismatched_keys(tmp_path):
    path = _save(tmp_path, _Model(bev=400).state_dict())
    with pytest.raises(CheckpointMismatchError) as err:
        check_checkpoint_fits(_Model(bev=100), path, 'tiny.py')
    msg = str(err.value)
    assert path in msg and 'with tiny.py' in msg
    assert '1 mismatched key(s)' in msg
    assert 'pts_bbox_head.bev_embedding.weight' in msg
    assert '[400, 4]' in msg and '[100, 4]' in msg


def test_encoder_export_is_refused_as_having_no_head(tmp_path):
    sd = {
        k: v
        for k, v in _Model().state_dict().items()
        if not k.startswith('paver_head')
    }
    path = _save(tmp_path, sd, meta=dict(format=EXPORT_FORMAT))
    with pytest.raises(CheckpointMismatchError) as err:
        check_checkpoint_fits(_Model(), path)
    msg = str(err.value)
    assert 'encoder export' in msg and '2 missing key(s)' in msg
    assert 'paver_head.weight' in msg


def test_nan_weights_are_refused(tmp_path):
    sd = _Model().state_dict()
    sd['paver_head.bias'][0] = float('nan')
    with pytest.raises(CheckpointMismatchError, match='paver_head.bias'):
        check_checkpoint_fits(_Model(), _save(tmp_path, sd))
