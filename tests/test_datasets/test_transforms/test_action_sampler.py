"""ActionSampler: rollout equations, LiDAR-frame poses, reproducible noise."""
import math
import zlib
from types import SimpleNamespace

import numpy as np
import pytest
import torch.utils.data

from mmdet3d.registry import TRANSFORMS
from projects.paver.datasets.transforms import ActionSampler
from projects.paver.ops.action_rollout import (control_families,
                                               ego_poses_to_lidar,
                                               rollout_controls, tile_controls)

# exact -90 deg yaw mount, LiDAR 0.94 m ahead of and 1.84 m above the axle
LIDAR2EGO_90 = np.array([[0., 1., 0., 0.94], [-1., 0., 0., 0.],
                         [0., 0., 1., 1.84], [0., 0., 0., 1.]])


def _results(token='tok', speed=7.5, lidar2ego=LIDAR2EGO_90):
    return dict(token=token, ego_speed=speed, lidar2ego=np.array(lidar2ego))


def test_rollout_against_hand_computation():
    states = rollout_controls(4.0, np.array([-2.0]), np.array([0.2]), 3, 0.5)
    v = [3.0, 2.0, 1.0]  # 4 - 2 * t * 0.5
    psi = [0.1, 0.2, 0.3]  # 0.2 * t * 0.5
    x = np.cumsum([vi * math.cos(p) * 0.5 for vi, p in zip(v, psi)])
    y = np.cumsum([vi * math.sin(p) * 0.5 for vi, p in zip(v, psi)])
    np.testing.assert_allclose(states[0], np.stack([x, y, psi, v], 1))
    assert states.shape == (1, 3, 4)
    # first step by hand: 3 * cos(0.1) * 0.5
    assert states[0, 0, 0] == pytest.approx(1.4925062479170388)
    assert states[0, 0, 1] == pytest.approx(0.14975012497024403)


def test_speed_never_negative_and_psi_is_w_t_dt():
    rng = np.random.default_rng(0)
    a = rng.uniform(-6, 3, 50)
    w = rng.uniform(-0.5, 0.5, 50)
    states = rollout_controls(3.0, a, w, 8, 0.5)
    assert (states[..., 3] >= 0).all()
    t = np.arange(1, 9) * 0.5
    np.testing.assert_allclose(states[..., 2], w[:, None] * t[None])
    stopped = rollout_controls(2.0, np.array([-4.0]), np.array([0.0]), 4, 0.5)
    np.testing.assert_allclose(stopped[0, :, 3], [0, 0, 0, 0])
    np.testing.assert_allclose(stopped[0, :, 0], [0, 0, 0, 0])
    # a negative speed is clamped to standing still
    assert (rollout_controls(-1.0, np.zeros(1), np.zeros(1), 2,
                             0.5) == 0).all()


def test_families_are_tiled_over_slots():
    fam = control_families((-1.0, 1.0), (0.0, 0.1, 0.2))
    np.testing.assert_array_equal(
        fam, [[-1, 0], [-1, .1], [-1, .2], [1, 0], [1, .1], [1, .2]])
    tiled = tile_controls(fam, 8)
    np.testing.assert_array_equal(tiled[6:], fam[:2])
    np.testing.assert_array_equal(tile_controls(fam, 1), fam[:1])
    with pytest.raises(ValueError, match='num_slots must be >= 1, got 0'):
        tile_controls(fam, 0)
    with pytest.raises(ValueError):
        control_families((), (0.0, ))


def test_lidar_poses_on_the_real_frame(nuscenes_demo_info):
    lidar2ego = np.array(
        nuscenes_demo_info['data_list'][0]['lidar_points']['lidar2ego'])
    sampler = ActionSampler(
        accels=(0.0, ), yaw_rates=(0.0, 0.3), num_slots=2, test_mode=True)
    out = sampler(_results(speed=8.0, lidar2ego=lidar2ego))
    states = out['action_states'].astype(np.float64)
    centers, headings = out['action_centers'], out['action_headings']
    # independent inverse of a rigid transform: R^T (p - t)
    rot, trans = lidar2ego[:3, :3], lidar2ego[:3, 3]
    ego = np.concatenate(
        [states[..., :2], np.zeros(states.shape[:2] + (1, ))], -1)
    np.testing.assert_allclose(
        centers, ((ego - trans) @ rot)[..., :2], atol=1e-4)
    d = np.stack([
        np.cos(states[..., 2]),
        np.sin(states[..., 2]),
        np.zeros(states.shape[:2])
    ], -1) @ rot
    np.testing.assert_allclose(
        headings, np.arctan2(d[..., 1], d[..., 0]), atol=1e-5)
    # straight ahead goes to LiDAR +y with heading ~ +90 deg
    straight = centers[0]
    assert np.all(np.diff(straight[:, 1]) > 3.9)  # 8 m/s * 0.5 s
    assert np.all(np.abs(straight[:, 0]) < 0.1)
    np.testing.assert_allclose(headings[0], math.pi / 2, atol=0.01)
    # the ego origin (rear axle) is 0.944 m behind the LiDAR, and the pose
    # is taken on the ground, 1.84 m below a sensor pitched by 0.0242 rad
    assert straight[0, 1] == pytest.approx(
        4.0 - 0.944 + 1.84 * 0.0242, abs=0.005)
    # a left turn (w > 0) bends towards LiDAR -x
    assert centers[1, -1, 0] < -1.0
    assert headings[1, -1] > math.pi / 2


def test_ego_to_lidar_round_trip_with_the_inverse():
    states = rollout_controls(5.0, np.array([0.5, -1.0]),
                              np.array([0.1, -0.2]), 6, 0.5)
    centers, headings = ego_poses_to_lidar(states, LIDAR2EGO_90)
    # exact 90 deg mount: LiDAR (x, y) = (-y_ego, x_ego - 0.94)
    np.testing.assert_allclose(centers[..., 0], -states[..., 1], atol=1e-12)
    np.testing.assert_allclose(
        centers[..., 1], states[..., 0] - 0.94, atol=1e-12)
    np.testing.assert_allclose(
        headings, states[..., 2] + math.pi / 2, atol=1e-12)
    with pytest.raises(ValueError, match='lidar2ego'):
        ego_poses_to_lidar(states, np.eye(3))


def test_outputs_shapes_dtypes_and_registry():
    sampler = TRANSFORMS.build(
        dict(type='ActionSampler', num_slots=7, num_steps=5))
    out = sampler(_results())
    assert out['action_states'].shape == (7, 5, 4)
    assert out['action_centers'].shape == (7, 5, 2)
    assert out['action_headings'].shape == (7, 5)
    assert out['action_controls'].shape == (7, 2)
    for key in ('action_states', 'action_centers', 'action_headings'):
        assert out[key].dtype == np.float32
        assert np.isfinite(out[key]).all()
    assert 'num_slots=7' in repr(sampler)


def test_test_mode_has_no_noise():
    sampler = ActionSampler(test_mode=True)
    a = sampler(_results())['action_controls']
    b = sampler(_results())['action_controls']
    np.testing.assert_array_equal(a, b)
    expected = tile_controls(
        control_families((-2.0, -1.0, 0.0, 1.0), (-0.15, 0.0, 0.15)), 12)
    np.testing.assert_array_equal(a, expected.astype(np.float32))


def _controls(sampler, token='tok'):
    return sampler(_results(token=token))['action_controls']


def test_same_seed_same_noise_and_different_seed_differs():
    a = _controls(ActionSampler(seed=3))
    b = _controls(ActionSampler(seed=3))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, _controls(ActionSampler(seed=4)))
    # Seeds that differ in their lowest bit only (and in the upper word).
    assert not np.allclose(
        _controls(ActionSampler(seed=2)), _controls(ActionSampler(seed=3)))
    assert not np.allclose(
        _controls(ActionSampler(seed=2**32)),
        _controls(ActionSampler(seed=2**33)))
    assert not np.allclose(a, _controls(ActionSampler(seed=3), token='other'))
    base = _controls(ActionSampler(test_mode=True))
    assert not np.allclose(a, base)
    assert np.abs(a - base).max() < 5 * 0.3


def test_noise_is_the_documented_generator():
    """``SeedSequence([seed low 32 bits, seed high 32 bits, crc32(token),
    epoch])`` normal draws, times the noise stds, added to the families;
    seed 0 and epoch 0 by default."""
    base = ActionSampler(test_mode=True).controls('tok')
    big = 2**40 + 5
    for sampler, seed in ((ActionSampler(), 0), (ActionSampler(seed=big),
                                                 big)):
        for epoch in (0, 3):
            entropy = [
                seed & 0xFFFFFFFF, seed >> 32,
                zlib.crc32(b'tok'), epoch
            ]
            noise = np.random.default_rng(
                np.random.SeedSequence(entropy)).standard_normal((12, 2))
            np.testing.assert_array_equal(
                sampler.controls('tok', epoch), base + noise * [0.3, 0.04])
        np.testing.assert_array_equal(
            sampler.controls('tok'), sampler.controls('tok', 0))
        assert sampler.sample_generator('tok').standard_normal() == \
            sampler.sample_generator('tok', 0).standard_normal()


def test_defaults_are_the_documented_ones():
    """docs/method.md, "Defaults (ours)"."""
    s = ActionSampler()
    assert (s.num_slots, s.num_steps, s.dt) == (12, 6, 0.5)
    assert (s.accels, s.yaw_rates) == ((-2.0, -1.0, 0.0, 1.0), (-0.15, 0.0,
                                                                0.15))
    assert (s.accel_noise, s.yaw_rate_noise, s.seed) == (0.3, 0.04, 0)
    out = s(_results())
    assert out['action_states'].shape == (12, 6, 4)


def _fake_worker_and_rank(monkeypatch) -> None:
    """Worker 1 of 2 with another seed, rank 1 of 2, for every caller."""
    import torch.distributed as tdist
    from mmengine import dist
    from mmengine.dist import get_dist_info, get_rank
    from torch.utils.data import get_worker_info
    from torch.utils.data._utils import worker
    info = SimpleNamespace(id=1, num_workers=2, seed=1234567890123)
    monkeypatch.setattr(worker, '_worker_info', info)
    monkeypatch.setattr(tdist, 'is_available', lambda: True)
    monkeypatch.setattr(tdist, 'is_initialized', lambda: True)
    monkeypatch.setattr(tdist, 'get_rank', lambda group=None: 1)
    monkeypatch.setattr(tdist, 'get_world_size', lambda group=None: 2)
    monkeypatch.setattr(tdist.distributed_c10d, '_get_default_group',
                        lambda: None)
    # The fakes took effect, whichever way the code asks.
    assert get_worker_info() is info and torch.utils.data.get_worker_info(
    ) is info
    assert get_rank() == dist.get_rank() == tdist.get_rank() == 1
    assert get_dist_info() == (1, 2)


def test_noise_depends_on_epoch_not_on_visits_workers_or_rank(monkeypatch):
    sampler = ActionSampler(seed=0)
    epoch0 = sampler(_results())['action_controls']
    # Seeing a token again in the same epoch (a resumed run, a padded
    # distributed batch) draws the same noise: no hidden visit counter.
    np.testing.assert_array_equal(epoch0,
                                  sampler(_results())['action_controls'])
    epoch1 = sampler(dict(_results(), epoch=1))['action_controls']
    assert not np.allclose(epoch0, epoch1)
    np.testing.assert_array_equal(
        epoch1,
        ActionSampler(seed=0)(dict(_results(), epoch=1))['action_controls'])
    # Worker and rank do not enter. Both are faked where every way of asking
    # reads them (torch's worker global and torch.distributed), so no import
    # style in the transform can bypass the fake; checked below.
    _fake_worker_and_rank(monkeypatch)
    np.testing.assert_array_equal(
        epoch0,
        ActionSampler(seed=0)(_results())['action_controls'])
    with pytest.raises(ValueError, match='epoch'):
        sampler(dict(_results(), epoch=-1))


def test_noise_statistics():
    sampler = ActionSampler(accel_noise=0.3, yaw_rate_noise=0.04, seed=1)
    base = tile_controls(
        control_families(sampler.accels, sampler.yaw_rates), 12)
    noise = np.stack([
        _controls(sampler, token=f't{i}') - base for i in range(200)
    ]).reshape(-1, 2)
    assert np.abs(noise.mean(0)).max() < 0.03
    np.testing.assert_allclose(noise.std(0), [0.3, 0.04], rtol=0.1)
    # Independent draws for a and w (2,400 pairs: |r| < 0.1 at far above
    # 3 sigma), not one draw scaled twice (r = 1).
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.1
    # Zero noise is allowed (one scale or both) and gives the base controls.
    quiet = ActionSampler(accel_noise=0.0, yaw_rate_noise=0.0, seed=1)
    np.testing.assert_array_equal(_controls(quiet), base.astype(np.float32))
    with pytest.raises(ValueError, match='noise scales must be >= 0'):
        ActionSampler(accel_noise=-0.1)
    with pytest.raises(ValueError, match='noise scales must be >= 0'):
        ActionSampler(yaw_rate_noise=-0.01)


def test_speed_and_lidar2ego_inputs():
    sampler = ActionSampler(test_mode=True)
    with pytest.raises(KeyError, match='ego_speed'):
        sampler(dict(token='t', lidar2ego=LIDAR2EGO_90))
    with pytest.raises(KeyError, match='ego_speed'):
        sampler(_results(speed=float('nan')))
    fallback = ActionSampler(test_mode=True, default_speed=5.0)
    out = fallback(
        dict(token='t', ego_speed=float('nan'), lidar2ego=LIDAR2EGO_90))
    assert out['action_states'][0, 0, 3] == pytest.approx(5.0 - 2.0 * 0.5)
    # mmdet3d info layout
    out = sampler(
        dict(
            token='t',
            ego_speed=2.0,
            lidar_points=dict(lidar2ego=LIDAR2EGO_90.tolist())))
    assert np.isfinite(out['action_centers']).all()
    with pytest.raises(KeyError, match='lidar2ego'):
        sampler(dict(token='t', ego_speed=2.0))
    with pytest.raises(
            ValueError,
            match=r"'lidar2ego'\] must be a finite \(4, 4\) matrix, got "
            r'shape \(3, 3\)'):
        sampler(_results(lidar2ego=np.eye(3)))
    nan_mount = LIDAR2EGO_90.copy()
    nan_mount[0, 3] = np.nan
    with pytest.raises(ValueError, match=r'finite \(4, 4\) matrix'):
        sampler(_results(lidar2ego=nan_mount))
    for bad in (dict(num_steps=0), dict(num_slots=0), dict(dt=0.0)):
        with pytest.raises(ValueError, match='needs num_slots >= 1'):
            ActionSampler(**bad)


class _EpochDataset(torch.utils.data.Dataset):
    """Four samples; indices from PaverEpochSampler carry the epoch."""

    def __init__(self) -> None:
        self.sampler = ActionSampler(seed=0)

    def __len__(self) -> int:
        return 4

    def __getitem__(self, idx: int) -> np.ndarray:
        epoch, i = divmod(idx, 4)
        return self.sampler(dict(_results(token=f't{i}'),
                                 epoch=epoch))['action_controls']


def _epochs(num_workers: int, persistent: bool) -> list:
    from projects.paver.datasets.samplers import PaverEpochSampler
    dataset = _EpochDataset()
    sampler = PaverEpochSampler(dataset, shuffle=False, seed=0)
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=None,
        sampler=sampler,
        num_workers=num_workers,
        persistent_workers=persistent)
    out = []
    for epoch in range(2):
        sampler.set_epoch(epoch)
        out.append(np.stack([x.numpy() for x in loader]))
    return out


def test_real_dataloader_noise_is_per_epoch_whatever_the_workers():
    main = _epochs(0, False)
    assert not np.allclose(main[0][0], main[0][1])  # samples differ
    assert not np.allclose(main[0], main[1])  # epochs differ
    for workers, persistent in ((2, False), (2, True), (1, True)):
        got = _epochs(workers, persistent)
        np.testing.assert_array_equal(got[0], main[0])
        np.testing.assert_array_equal(got[1], main[1])


def test_speed_rules_raise_instead_of_clamping():
    sampler = ActionSampler(test_mode=True)
    with pytest.raises(ValueError, match='-5 m/s is outside'):
        sampler(_results(speed=-5.0))
    with pytest.raises(ValueError, match='80 m/s is outside'):
        sampler(_results(speed=80.0))
    # The default bound is the documented 50 m/s (docs/configs.md), both
    # ends closed: 50 is a speed, 50.5 is refused.
    assert np.isfinite(sampler(_results(speed=50.0))['action_states']).all()
    with pytest.raises(ValueError, match=r'50.5 m/s is outside \[0, 50\]'):
        sampler(_results(speed=50.5))
    with pytest.raises(TypeError, match="'7.5'"):
        sampler(_results(speed='7.5'))
    with pytest.raises(TypeError, match='got True'):  # a bool is no speed
        sampler(_results(speed=True))
    with pytest.raises(ValueError, match='-0.5 m/s is outside'):
        sampler(_results(speed=-0.5))
    # The fallback may be the bound itself.
    assert ActionSampler(default_speed=50.0).default_speed == 50.0
    assert np.isfinite(sampler(_results(speed=0.0))['action_states']).all()
    with pytest.raises(ValueError, match='default_speed'):
        ActionSampler(default_speed=-1.0)
    # 0 m/s is a valid fallback (standing still): the rollouts stay put;
    # at 1 m/s each 0.5 s step moves 0.5 m.

    def straight_at(default_speed):
        sampler = ActionSampler(
            num_slots=1,
            test_mode=True,
            default_speed=default_speed,
            accels=(0.0, ),
            yaw_rates=(0.0, ))
        centers = sampler(_results(speed=None))['action_centers'][0]
        return np.hypot(*np.diff(centers, axis=0).T)

    np.testing.assert_allclose(straight_at(0.0), 0.0, atol=1e-12)
    np.testing.assert_allclose(straight_at(1.0), 0.5, rtol=1e-6)


def test_a_single_step_motion_is_allowed():
    one = ActionSampler(num_slots=4, num_steps=1, test_mode=True)(_results())
    three = ActionSampler(num_slots=4, num_steps=3, test_mode=True)(_results())
    assert one['action_centers'].shape == (4, 1, 2)
    # The one step is the first step of the longer rollout.
    np.testing.assert_allclose(one['action_centers'][:, 0],
                               three['action_centers'][:, 0])
