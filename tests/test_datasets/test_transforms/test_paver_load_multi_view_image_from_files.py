"""PaverLoadMultiViewImageFromFiles: a bad image names its file."""
import cv2
import numpy as np
import pytest

from projects.paver.datasets.transforms import PaverLoadMultiViewImageFromFiles

CAMS = ('CAM_FRONT', 'CAM_BACK')


def _write_images(tmp_path):
    rng = np.random.default_rng(0)
    paths = []
    for cam in CAMS:
        path = str(tmp_path / f'{cam}.jpg')
        cv2.imwrite(path, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
        paths.append(path)
    return paths


def _results(paths):
    return dict(
        token='tok-7',
        images={
            cam: dict(
                img_path=p,
                cam2img=np.eye(3).tolist(),
                lidar2cam=np.eye(4).tolist())
            for cam, p in zip(CAMS, paths)
        })


def test_loads_good_images_like_mmdet3d(tmp_path):
    paths = _write_images(tmp_path)
    out = PaverLoadMultiViewImageFromFiles(num_views=2).transform(
        _results(paths))
    assert len(out['img']) == 2 and out['img'][0].shape == (48, 64, 3)
    np.testing.assert_array_equal(out['img'][1], cv2.imread(paths[1]))


def test_truncated_jpeg_names_file_camera_and_sample(tmp_path):
    paths = _write_images(tmp_path)
    data = open(paths[1], 'rb').read()
    with open(paths[1], 'wb') as f:
        f.write(data[:len(data) // 2])
    # OpenCV alone decodes it (grey-padded) without a word.
    assert cv2.imread(paths[1]) is not None
    with pytest.raises(ValueError, match='truncated JPEG') as err:
        PaverLoadMultiViewImageFromFiles(num_views=2).transform(
            _results(paths))
    assert paths[1] in str(err.value) and 'CAM_BACK' in str(err.value)
    assert 'tok-7' in str(err.value)


def test_unreadable_image_names_file(tmp_path):
    paths = _write_images(tmp_path)
    with open(paths[0], 'wb') as f:
        f.write(b'not an image at all')
    with pytest.raises(ValueError, match='not a readable image') as err:
        PaverLoadMultiViewImageFromFiles(num_views=2).transform(
            _results(paths))
    assert paths[0] in str(err.value) and 'CAM_FRONT' in str(err.value)
    # A JPEG whose end-of-image marker starts exactly 64 bytes before the
    # end, or one of 20 bytes (all of it its tail), is not truncated, only
    # unreadable.
    for body, end in ((bytes(100), b'\xff\xd9' + bytes(62)), (bytes(16),
                                                              b'\xff\xd9')):
        data = b'\xff\xd8' + body + end
        paths = _write_images(tmp_path)
        with open(paths[1], 'wb') as f:
            f.write(data)
        with pytest.raises(ValueError) as err:
            PaverLoadMultiViewImageFromFiles(num_views=2).transform(
                _results(paths))
        assert str(
            err.value).endswith(f'not a readable image ({len(data)} bytes)')


def test_byte_check_reads_the_same_ends_from_any_backend(tmp_path):
    """The local shortcut and a file backend give the byte check the same
    first 2 and last 64 bytes (a file of 200 distinct-ish bytes)."""
    path = tmp_path / 'x.jpg'
    path.write_bytes(bytes(range(200)))
    local = PaverLoadMultiViewImageFromFiles(to_float32=True)._ends(str(path))
    backend = PaverLoadMultiViewImageFromFiles(
        to_float32=True, backend_args=dict(backend='local'))._ends(str(path))
    assert local == backend == (bytes([0, 1]), bytes(range(136, 200)), 200)
    # A file shorter than 64 bytes: its whole self is the tail.
    path.write_bytes(bytes(range(50)))
    reader = PaverLoadMultiViewImageFromFiles(to_float32=True)
    assert reader._ends(str(path)) == (bytes([0, 1]), bytes(range(50)), 50)
