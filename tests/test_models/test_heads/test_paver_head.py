"""PaverHead: parameter counts, masking, sampling geometry on its grid,
loss."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

import projects.paver.models  # noqa: F401  (registers PaverHead)
from mmdet3d.registry import MODELS
from projects.paver.structures import BEVGrid

PC_RANGE = (-15., -30., -2., 15., 30., 2.)
VARIANTS = {
    '10K': dict(proj_channels=16, proj_kernel_size=1, hidden_channels=256),
    '30K': dict(proj_channels=32, proj_kernel_size=1, hidden_channels=512),
    '90K': dict(proj_channels=32, proj_kernel_size=3, hidden_channels=512),
}


def build_head(hw=(4, 4), pc_range=PC_RANGE, **kwargs):
    """A head on the ``hw`` grid over ``pc_range``."""
    grid = dict(point_cloud_range=list(pc_range), bev_hw=hw)
    return MODELS.build(dict(type='PaverHead', bev_grid=grid, **kwargs))


def num_params(module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize('name,total,parts', [
    ('10K', 10258, (256, 4112, 5376, 514)),
    ('30K', 28450, (256, 8224, 18944, 1026)),
    ('90K', 93986, (256, 73760, 18944, 1026)),
])
def test_parameter_counts_exact(name, total, parts):
    head = build_head(**VARIANTS[name])
    assert num_params(head) == total
    got = (head.mask_token.numel(), num_params(head.projector),
           num_params(head.mlp[0]), num_params(head.mlp[2]))
    assert got == parts
    assert tuple(head.mask_token.shape) == (1, 256, 1, 1)


def test_no_action_state_first_layer_takes_cp():
    head = build_head(**VARIANTS['10K'], use_action_state=False)
    assert head.mlp[0].in_features == 16
    assert num_params(head) == 256 + 4112 + (16 * 256 + 256) + 514
    out = head(
        torch.randn(1, 256, 4, 4), torch.zeros(1, 2, 3, 2),
        torch.zeros(1, 2, 3, 4), torch.zeros(1, 4, 4, dtype=torch.bool))
    assert out[0].shape == (1, 2, 3)


def test_mask_changes_only_corridor_cells_and_leaves_f_untouched():
    torch.manual_seed(0)
    head = build_head()
    feats = torch.randn(2, 256, 10, 8)
    before = feats.clone()
    mask = torch.zeros(2, 10, 8, dtype=torch.bool)
    mask[0, 3:5, 2] = True
    mask[1, 9, 7] = True
    masked = head.mask_features(feats, mask)
    assert torch.equal(feats, before)  # F itself is unchanged
    assert masked.data_ptr() != feats.data_ptr()
    m = mask[:, None].expand_as(feats)
    assert torch.equal(masked[~m], feats[~m])
    token = head.mask_token.detach().expand(2, 256, 10, 8)
    assert torch.equal(masked[m], token[m])


def _identity_head(channels: int = 2, **kwargs):
    """Projector = identity on ``channels`` so z is F sampled."""
    kwargs.setdefault('hw', (20, 10))
    head = build_head(
        in_channels=channels,
        proj_channels=channels,
        hidden_channels=8,
        use_mask=False,
        **kwargs)
    with torch.no_grad():
        head.projector.weight.copy_(torch.eye(channels)[:, :, None, None])
        head.projector.bias.zero_()
    return head


def test_sampling_geometry_rows_y_cols_x_align_corners_false():
    """F holds each cell's metric centre (x, y): sampling at a metric point
    inside the grid returns the point (bilinear of a linear field), and a
    cell centre returns exactly that cell's value."""
    bev_h, bev_w = 20, 10  # rows along y (60 m), cols along x (30 m)
    dx, dy = 30. / bev_w, 60. / bev_h
    cols = torch.arange(bev_w, dtype=torch.float64)
    rows = torch.arange(bev_h, dtype=torch.float64)
    xc = PC_RANGE[0] + (cols + 0.5) * dx
    yc = PC_RANGE[1] + (rows + 0.5) * dy
    feats = torch.stack(
        [xc[None, :].expand(bev_h, bev_w),
         yc[:, None].expand(bev_h, bev_w)])[None].float()
    head = _identity_head()
    proj = head.projector(feats)
    # Cell (row 3, col 7) centre, and two arbitrary interior points.
    pts = torch.tensor([[[xc[7], yc[3]], [1.234, -7.5], [-13.4, 27.0]]],
                       dtype=torch.float32)[:, :, None]  # (1, 3, 1, 2)
    grid = head.centers_to_grid(pts).view(1, 3, 1, 2)
    z = F.grid_sample(proj, grid, align_corners=False)[0, :, :, 0].T
    torch.testing.assert_close(z, pts[0, :, 0], atol=1e-5, rtol=0)
    # The same through forward: logits are the MLP on [z ; states].
    states = torch.zeros(1, 3, 1, 4)
    risk, unknown = head(feats, pts, states)
    expected = head.mlp(torch.cat([z, states.view(3, 4)], -1))
    torch.testing.assert_close(risk[0, :, 0], expected[:, 0])
    torch.testing.assert_close(unknown[0, :, 0], expected[:, 1])


def test_grid_formula_edges():
    head = build_head()
    c = torch.tensor([[-15., -30.], [15., 30.], [0., 0.]])
    g = head.centers_to_grid(c)
    torch.testing.assert_close(g, torch.tensor([[-1., -1.], [1., 1.], [0.,
                                                                       0.]]))


def _toy_inputs(bs=2, s=3, t=4, hw=(10, 8), seed=0):
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(bs, 256, *hw, generator=g, requires_grad=True)
    centers = torch.rand(
        bs, s, t, 2, generator=g) * torch.tensor([30., 60.]) + torch.tensor(
            [-15., -30.])
    states = torch.randn(bs, s, t, 4, generator=g)
    mask = torch.rand(bs, *hw, generator=g) > 0.5
    risk = torch.rand(bs, s, t, generator=g)
    unknown = torch.rand(bs, s, t, generator=g)
    valid = torch.rand(bs, s, t, generator=g) > 0.3
    return feats, centers, states, mask, risk, unknown, valid


def test_loss_equals_weighted_bce_over_valid_entries():
    torch.manual_seed(0)
    head = build_head(hw=(10, 8))
    feats, centers, states, mask, risk, unknown, valid = _toy_inputs()
    r_hat, u_hat = head(feats, centers, states, mask)
    losses = head.loss(r_hat, u_hat, risk, unknown, valid)
    exp_r = F.binary_cross_entropy_with_logits(r_hat[valid], risk[valid])
    exp_u = 0.5 * F.binary_cross_entropy_with_logits(u_hat[valid],
                                                     unknown[valid])
    torch.testing.assert_close(losses['loss_risk'], exp_r)
    torch.testing.assert_close(losses['loss_unknown'], exp_u)


def test_zero_valid_entries_zero_loss_that_backpropagates():
    head = build_head(hw=(10, 8))
    feats, centers, states, mask, risk, unknown, _ = _toy_inputs()
    risk[:] = float('nan')  # invalid entries may carry 0/0 targets
    centers[0, 0, 0] = float('nan')
    valid = torch.zeros(2, 3, 4, dtype=torch.bool)
    r_hat, u_hat = head(feats, centers, states, mask)
    losses = head.loss(r_hat, u_hat, risk, unknown, valid)
    total = losses['loss_risk'] + losses['loss_unknown']
    assert total.item() == 0.0 and total.requires_grad
    total.backward()
    for name, p in list(head.named_parameters()) + [('F', feats)]:
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() == 0, name


def test_nan_targets_of_invalid_entries_do_not_leak():
    head = build_head(hw=(10, 8))
    feats, centers, states, mask, risk, unknown, valid = _toy_inputs()
    risk[~valid] = float('nan')
    unknown[~valid] = float('nan')
    r_hat, u_hat = head(feats, centers, states, mask)
    losses = head.loss(r_hat, u_hat, risk, unknown, valid)
    sum(losses.values()).backward()
    assert all(torch.isfinite(v) for v in losses.values())
    assert all(torch.isfinite(p.grad).all() for p in head.parameters())


@pytest.mark.parametrize('use_mask', [True, False])
def test_mask_token_gradient_only_with_masking(use_mask):
    head = build_head(hw=(10, 8), **VARIANTS['90K'], use_mask=use_mask)
    feats, centers, states, mask, risk, unknown, valid = _toy_inputs()
    # Put every centre inside the corridor so masking matters.
    mask[:] = True
    r_hat, u_hat = head(feats, centers, states, mask)
    sum(head.loss(r_hat, u_hat, risk, unknown, valid).values()).backward()
    if use_mask:
        assert head.mask_token.grad.abs().sum() > 0
        assert feats.grad.abs().sum() == 0  # F fully replaced by the token
    else:
        assert head.mask_token.grad is None
        assert feats.grad.abs().sum() > 0
    assert head.projector.weight.grad.abs().sum() > 0


def test_missing_corridor_mask_and_bad_shapes_raise():
    head = build_head()
    feats = torch.randn(1, 256, 4, 4)
    with pytest.raises(ValueError, match='corridor_mask'):
        head(feats, torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3, 4))
    with pytest.raises(ValueError, match='corridor_mask shape'):
        head(feats, torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3, 4),
             torch.zeros(1, 5, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match='states'):
        head(feats, torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3, 3),
             torch.zeros(1, 4, 4, dtype=torch.bool))


def test_sampling_follows_a_non_default_grid():
    """50 x 40 cells over x [-10, 10), y [-20, 20) (0.5 m x 0.8 m): the head
    samples F at the cell holding each centre, the grid's own geometry."""
    grid = BEVGrid((-10., -20., -2., 10., 20., 2.), (50, 40))
    head = _identity_head(
        channels=1, hw=grid.bev_hw, pc_range=grid.point_cloud_range)
    assert head.bev_grid == grid
    feats = torch.arange(
        grid.num_cells, dtype=torch.float32).view(1, 1, *grid.bev_hw)
    # F holds each cell's index q = row * W + col; sample three cell centres,
    # then check the outer edges map to -1 / 1.
    x, y = grid.cell_centers()
    cells = [(0, 0), (7, 3), (49, 39)]
    pts = torch.tensor([[x[r, c], y[r, c]] for r, c in cells],
                       dtype=torch.float32).view(1, 3, 1, 2)
    z = F.grid_sample(
        head.projector(feats),
        head.centers_to_grid(pts).view(1, 3, 1, 2),
        align_corners=False).flatten()
    np.testing.assert_allclose(
        z.detach().numpy(), [r * 40 + c for r, c in cells], atol=1e-3)
    torch.testing.assert_close(
        head.centers_to_grid(torch.tensor([[-10., -20.], [10., 20.]])),
        torch.tensor([[-1., -1.], [1., 1.]]))


def test_features_off_the_grid_and_no_grid_raise():
    head = build_head(hw=(10, 8))
    with pytest.raises(ValueError, match=r'\(B, C, 10, 8\)'):
        head(
            torch.randn(1, 256, 8, 10), torch.zeros(1, 2, 3, 2),
            torch.zeros(1, 2, 3, 4), torch.zeros(1, 8, 10, dtype=torch.bool))
    with pytest.raises(TypeError, match='bev_grid'):
        MODELS.build(dict(type='PaverHead'))  # no default grid
