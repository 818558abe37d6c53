"""mmcv's CUDA deformable-attention kernel against the CPU (PyTorch) path.

Runs only where CUDA is present (skipped with the reason elsewhere). The
tolerances are provisional: mmcv's own op test compares its CUDA and PyTorch
paths at atol 1e-3 / rtol 1e-2 in float32; they are to be replaced by the
ones measured with ``tools/benchmark_step.py`` on a GPU.
"""
import copy

import pytest
import torch

from mmdet3d.registry import MODELS
from projects.paver.models.layers.ms_deform_attn_dispatch import ms_deform_attn

requires_cuda = pytest.mark.skipif(
    not torch.cuda.is_available(),
    reason='CUDA parity needs a CUDA device and mmcv built with CUDA ops')
ATOL, RTOL = 1e-3, 1e-2


def _op_inputs(
        levels=((20, 20), (10, 10)),
        bs=2,
        heads=8,
        dims=32,
        queries=50,
        points=4,
        seed=0):
    g = torch.Generator().manual_seed(seed)
    shapes = torch.tensor(levels, dtype=torch.long)
    start = torch.cat([shapes.new_zeros(1), shapes.prod(1).cumsum(0)[:-1]])
    keys = int(shapes.prod(1).sum())
    value = torch.randn(bs, keys, heads, dims, generator=g)
    loc = torch.rand(bs, queries, heads, len(levels), points, 2, generator=g)
    weights = torch.rand(bs, queries, heads, len(levels), points, generator=g)
    weights = weights / weights.sum((-1, -2), keepdim=True)
    return value, shapes, start, loc, weights


@requires_cuda
@pytest.mark.parametrize('bs', [1, 4])
def test_op_cuda_equals_cpu(bs):
    args = _op_inputs(bs=bs)
    cpu = ms_deform_attn(*args)
    cuda = ms_deform_attn(*[a.cuda() for a in args]).cpu()
    assert cuda.dtype == torch.float32 and cuda.shape == cpu.shape
    torch.testing.assert_close(cuda, cpu, atol=ATOL, rtol=RTOL)


@requires_cuda
@pytest.mark.parametrize('bs', [1, 2])
def test_encoder_cuda_equals_cpu(small_model_cfg, make_metas, bs):
    torch.manual_seed(0)
    model = MODELS.build(copy.deepcopy(small_model_cfg))
    model.init_weights()
    model.eval()
    g = torch.Generator().manual_seed(1)
    imgs = torch.randn(bs, 6, 3, 64, 96, generator=g) * 50
    metas = make_metas(bs, (64, 96))
    with torch.no_grad():
        cpu = model.extract_feat(dict(imgs=imgs), metas)
        cuda = model.cuda().extract_feat(dict(imgs=imgs.cuda()), metas).cpu()
    assert cuda.shape == cpu.shape
    torch.testing.assert_close(cuda, cpu, atol=ATOL, rtol=RTOL)
