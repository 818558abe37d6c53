"""PaverMultiViewScalePad: sizes, padding and the scaled projection."""
import numpy as np
import pytest

from projects.paver.datasets.transforms import PaverMultiViewScalePad


def _results(num_views=2, hw=(900, 1600)):
    rng = np.random.default_rng(0)
    cam2img = np.array([[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1.0]])
    lidar2cam = np.eye(4)
    lidar2cam[:3, :3] = [[1, 0, 0], [0, 0, -1],
                         [0, 1, 0]]  # LiDAR y forward -> cam z
    lidar2cam[:3, 3] = [0.02, -0.33, -0.43]
    return dict(
        img=[
            rng.integers(1, 255, (*hw, 3), dtype=np.uint8)
            for _ in range(num_views)
        ],
        cam2img=[cam2img] * num_views,
        lidar2cam=[lidar2cam] * num_views)


@pytest.mark.parametrize('scale,expected', [(0.4, (384, 640, 360)),
                                            (0.8, (736, 1280, 720))])
def test_vad_sizes(scale, expected):
    out = PaverMultiViewScalePad(
        scale=scale, size_divisor=32).transform(_results())
    padded_h, padded_w, resized_h = expected
    assert [img.shape for img in out['img']] == [(padded_h, padded_w, 3)] * 2
    assert out['img_shape'] == [(padded_h, padded_w)] * 2
    assert out['resize_img_shape'] == [(resized_h, padded_w)] * 2
    assert all(img[resized_h:].max() == 0 and img[:resized_h].min() > 0
               for img in out['img'])
    assert out['scale_factor'] == scale


def test_projection_scales_pixel_rows_only():
    results = _results()
    point = np.array([2.0, 20.0, 0.5, 1.0])  # LiDAR frame, 20 m ahead
    pix = results['cam2img'][0] @ (results['lidar2cam'][0] @ point)[:3]
    uv = pix[:2] / pix[2]
    out = PaverMultiViewScalePad(scale=0.4).transform(results)
    proj = out['lidar2img'][0] @ point
    np.testing.assert_allclose(proj[:2] / proj[2], uv * 0.4, rtol=1e-12)
    np.testing.assert_allclose(proj[2], pix[2])  # depth unchanged
    assert out['cam2img'][0].shape == (4, 4)


def test_matrices_are_the_scaled_padded_intrinsics_exactly():
    """cam2img: diag(s, s, 1, 1) times the intrinsics padded to 4 x 4
    (3 x 3 or 3 x 4 given); lidar2img: that times lidar2cam."""
    results = _results()
    k3 = np.asarray(results['cam2img'][0], dtype=np.float64)[:3, :3]
    p34 = np.hstack([k3, [[1.0], [2.0], [3.0]]])
    results['cam2img'] = [p34] + [k3] * (len(results['cam2img']) - 1)
    l2c = [np.asarray(m, dtype=np.float64) for m in results['lidar2cam']]
    out = PaverMultiViewScalePad(scale=0.4).transform(results)
    for i, given in enumerate([p34, k3]):
        padded = np.eye(4)
        padded[:3, :given.shape[1]] = given
        want = np.diag([0.4, 0.4, 1.0, 1.0]) @ padded
        np.testing.assert_array_equal(out['cam2img'][i], want)
        np.testing.assert_array_equal(out['lidar2img'][i], want @ l2c[i])


def test_mismatched_calibration_is_refused():
    results = _results()
    results['cam2img'] = results['cam2img'][:1]
    with pytest.raises(ValueError, match='2 images but 1 cam2img'):
        PaverMultiViewScalePad().transform(results)


def test_bad_arguments_defaults_and_repr():
    with pytest.raises(ValueError, match='scale'):
        PaverMultiViewScalePad(scale=0)
    with pytest.raises(ValueError, match='size_divisor must be >= 1, got 0'):
        PaverMultiViewScalePad(size_divisor=0)
    # Divisor 1 pads nothing: 0.5 x 45 x 81 is 23 x 41 (rounded half up).
    out = PaverMultiViewScalePad(
        scale=0.5, size_divisor=1).transform(_results(1, (45, 81)))
    assert out['img'][0].shape == (23, 41, 3)
    # The defaults are VAD-Tiny's (0.4, padded to 32 with zeros), as
    # test_vad_sizes checks them given.
    default = PaverMultiViewScalePad().transform(_results())
    assert default['img'][0].shape == (384, 640, 3)
    assert default['img'][0][360:].max() == 0
    assert repr(PaverMultiViewScalePad()) == (
        "PaverMultiViewScalePad(scale=0.4, size_divisor=32, pad_val=0.0, "
        "interpolation='bilinear')")
