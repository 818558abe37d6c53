"""PaverLoadPointsFromFile: a sweep of the wrong size names its file."""
import numpy as np
import pytest

from projects.paver.datasets.transforms import PaverLoadPointsFromFile


def _results(path, token='tok-1'):
    return dict(lidar_points=dict(lidar_path=str(path)), token=token)


def test_loads_a_whole_sweep_like_mmdet3d(tmp_path):
    points = np.arange(35, dtype=np.float32).reshape(7, 5)
    path = tmp_path / 'sweep.pcd.bin'
    points.tofile(path)
    out = PaverLoadPointsFromFile(
        coord_type='LIDAR', load_dim=5, use_dim=5).transform(_results(path))
    np.testing.assert_array_equal(out['points'].tensor.numpy(), points)


def test_truncated_sweep_names_file_size_and_sample(tmp_path):
    path = tmp_path / 'cut.pcd.bin'
    np.zeros(5 * 10 + 3, np.float32).tofile(path)  # 10 points + 12 bytes
    loader = PaverLoadPointsFromFile(coord_type='LIDAR', load_dim=5, use_dim=5)
    with pytest.raises(ValueError) as err:
        loader.transform(_results(path))
    msg = str(err.value)
    assert str(path) in msg and '212 bytes' in msg and 'load_dim=5' in msg
    assert 'tok-1' in msg
    assert 'load_dim=5' in repr(loader)


@pytest.mark.parametrize('cut', [7, 4, 1])
def test_sweep_cut_by_bytes_or_a_float_names_file_size_and_sample(
        tmp_path, cut):
    """A sweep of 10 points cut by 7 bytes (no whole number of floats), by
    4 bytes (one float) or by 1 byte: the message of every other size
    error, naming the file, its size, the point size and the sample."""
    path = tmp_path / 'cut.pcd.bin'
    path.write_bytes(np.zeros(5 * 10, np.float32).tobytes()[:-cut])
    loader = PaverLoadPointsFromFile(coord_type='LIDAR', load_dim=5, use_dim=5)
    with pytest.raises(ValueError) as err:
        loader.transform(_results(path))
    assert str(err.value) == (
        f'sample tok-1: {path}: {200 - cut} bytes is not a whole number of '
        'points of load_dim=5 float32 values (20 bytes each); the file is '
        'truncated or has another layout')


def test_npy_sweeps_are_checked_too(tmp_path):
    points = np.arange(35, dtype=np.float32).reshape(7, 5)
    good = tmp_path / 'sweep.npy'
    np.save(good, points)
    loader = PaverLoadPointsFromFile(coord_type='LIDAR', load_dim=5, use_dim=5)
    out = loader.transform(_results(good))
    np.testing.assert_array_equal(out['points'].tensor.numpy(), points)
    cut = tmp_path / 'cut.npy'
    np.save(cut, np.zeros(53, np.float32))
    with pytest.raises(ValueError, match=r'cut.npy: 212 bytes is not a whole'):
        loader.transform(_results(cut))
    # Read without running code: an array of pickled objects is refused.
    objects = tmp_path / 'objects.npy'
    np.save(objects, np.array([dict(x=1)] * 5, dtype=object))
    with pytest.raises(ValueError, match='allow_pickle=False'):
        loader.transform(_results(objects))


def test_the_sample_is_named_once_and_only_when_known(tmp_path):
    path = tmp_path / 'tok-9.pcd.bin'  # the file name holds the token
    path.write_bytes(np.zeros(12, np.float32).tobytes()[:-1])
    loader = PaverLoadPointsFromFile(coord_type='LIDAR', load_dim=5, use_dim=5)
    for token in ('tok-9', None):
        with pytest.raises(ValueError) as err:
            loader.transform(_results(path, token))
        assert str(err.value).startswith(f'{path}: 47 bytes'), token


def test_a_storage_backend_without_the_file_falls_back_to_mmdet3d(
        tmp_path, monkeypatch):
    """mmengine's get raising ConnectionError (a remote backend that cannot
    be reached) leaves the reading to mmdet3d's own loader."""
    from projects.paver.datasets.transforms import paver_load_points_from_file
    points = np.arange(35, dtype=np.float32).reshape(7, 5)
    path = tmp_path / 'sweep.pcd.bin'
    points.tofile(path)

    def unreachable(*args, **kwargs):
        raise ConnectionError('no route to the bucket')

    monkeypatch.setattr(paver_load_points_from_file, 'get', unreachable)
    out = PaverLoadPointsFromFile(
        coord_type='LIDAR', load_dim=5, use_dim=5).transform(_results(path))
    np.testing.assert_array_equal(out['points'].tensor.numpy(), points)
