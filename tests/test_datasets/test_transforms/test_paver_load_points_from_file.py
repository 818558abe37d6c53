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
