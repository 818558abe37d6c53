"""The export of a seeded synthetic source is bit-identical to the recorded
one, for every target.

``encoder_state_dict(target, seed=0)`` depends on no model code; it is
saved as a Runner checkpoint (``paver_checkpoint``, no PAVER head) and
exported with :func:`projects.paver.transfer.build_export`. The recorded
value is the sha256 of the JSON list of ``[key, tensor_sha256]`` pairs in
export order (:func:`projects.paver.transfer.tensor_sha256`: dtype, shape
and bytes). The VAD-Tiny and VAD-Base digests are those of the export as
``tools/export_encoder.py`` wrote it at commit 88b2ff0; GenAD and
Bench2DriveZoo's VAD-Base take those encoders under the same names, hence
the same digests; UniAD-Tiny's was recorded with the export at commit
c1f294a.
"""
import hashlib
import json

import pytest
import torch

from projects.paver.transfer import TARGETS, build_export, tensor_sha256
from tests.test_transfer._checkpoints import (encoder_state_dict,
                                              paver_checkpoint)

_TINY = '2a237573be994ba713798ca2dc6b5fb7eba33c40a89f3a75373f6c6d1b149bd9'
_BASE = 'cd06fed1dee4414f137a5ff727be5ccc3e23ade9180756281b7237e17ff2c613'
_UNIAD = '24904e32a0152cf34bb5d2a172abcab5382c3205c215cbe66a8a2660b547505c'

#: target -> (tensors, digest of the export of encoder_state_dict(seed=0)).
RECORDED = {
    'vad-tiny': (411, _TINY),
    'vad-base': (499, _BASE),
    'genad': (411, _TINY),
    'uniad-tiny-b2d': (421, _UNIAD),
    'vad-base-b2d': (499, _BASE),
}


def test_every_target_is_recorded():
    assert sorted(RECORDED) == sorted(TARGETS)


@pytest.mark.parametrize('target', sorted(RECORDED))
def test_synthetic_source_exports_to_the_recorded_tensors(target, tmp_path):
    num_tensors, digest = RECORDED[target]
    src = str(tmp_path / f'{target}.pth')
    torch.save(
        paver_checkpoint(encoder_state_dict(target, 0), with_head=False), src)
    result = build_export(src, target)
    got = [[k, tensor_sha256(v)] for k, v in result['state_dict'].items()]
    assert len(got) == num_tensors
    assert hashlib.sha256(json.dumps(got).encode()).hexdigest() == digest
