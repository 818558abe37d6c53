"""PaverLoadB2DPoints: a Bench2Drive LAZ sweep into the infos' LiDAR frame."""
import numpy as np
import pytest

from projects.paver.datasets.transforms import PaverLoadB2DPoints
from projects.paver.demo.b2d_writer import _write_laz
from projects.paver.structures.carla_frames import (INFO_LIDAR_TO_RIGHT_HANDED,
                                                    LEFT2RIGHT,
                                                    LEFT_HANDED_TO_INFO_LIDAR,
                                                    carla_matrix, laz_to_lidar)

# Bench2Drive's LiDAR mount (tools/data_collect.py): 0.39 m behind the ego
# origin, 1.84 m up, no rotation; the infos' lidar2ego after prepare_B2D.py.
RAW_LIDAR2EGO = carla_matrix((-0.39, 0.0, 1.84), (0.0, 0.0, 0.0))
INFO_LIDAR2EGO = LEFT2RIGHT @ RAW_LIDAR2EGO @ LEFT2RIGHT @ \
    INFO_LIDAR_TO_RIGHT_HANDED


def _results(path, **extra) -> dict:
    return dict(
        lidar_points=dict(lidar_path=str(path)),
        lidar2ego=INFO_LIDAR2EGO,
        token='clip/00007',
        **extra)


def test_points_land_in_the_info_lidar_frame(tmp_path):
    # CARLA ego frame (x forward, y right): 10 m ahead, 3 m to the right,
    # and a point on the ground under the sensor.
    laz = np.array([[10.0, 3.0, 0.5], [-0.39, 0.0, 0.0]])
    path = tmp_path / '00007.laz'
    _write_laz(str(path), laz)
    out = PaverLoadB2DPoints().transform(_results(path))
    points = out['points'].tensor.numpy()
    assert points.dtype == np.float32 and points.shape == (2, 3)
    # LiDAR frame: +x right, +y forward, origin at the sensor.
    np.testing.assert_allclose(
        points, [[3.0, 10.39, 0.5 - 1.84], [0.0, 0.0, -1.84]], atol=1.5e-3)


def test_lidar_frame_agrees_with_world2lidar():
    """The point transform names the same frame as the infos' world2lidar
    (LEFT_HANDED_TO_INFO_LIDAR @ world2lidar_raw @ LEFT2RIGHT)."""
    ego2world_raw = carla_matrix((120.0, -40.0, 0.3), (2.0, -1.0, 33.0))
    world2lidar = LEFT_HANDED_TO_INFO_LIDAR @ np.linalg.inv(
        ego2world_raw @ RAW_LIDAR2EGO) @ LEFT2RIGHT
    p_laz = np.array([7.0, -2.0, 1.0, 1.0])  # CARLA ego frame
    p_world = LEFT2RIGHT @ ego2world_raw @ p_laz  # right-handed world
    np.testing.assert_allclose(
        laz_to_lidar(INFO_LIDAR2EGO) @ p_laz, world2lidar @ p_world, atol=1e-9)
    np.testing.assert_allclose(
        LEFT_HANDED_TO_INFO_LIDAR,
        np.linalg.inv(INFO_LIDAR_TO_RIGHT_HANDED) @ LEFT2RIGHT)


def test_errors_name_file_and_frame(tmp_path, monkeypatch):
    loader = PaverLoadB2DPoints()
    with pytest.raises(FileNotFoundError, match=r'clip/00007.*missing\.laz'):
        loader.transform(_results(tmp_path / 'missing.laz'))
    bad = tmp_path / 'bad.laz'
    bad.write_bytes(b'not a las file')
    with pytest.raises(ValueError, match=r'clip/00007.*bad\.laz') as err:
        loader.transform(_results(bad))
    assert 'lazrs' not in str(err.value)
    # laspy's errors without a LAZ backend get the install hint.
    import laspy
    for text in ('No LazBackend selected, cannot decompress data',
                 'cannot decompress: no backend', 'LazBackend missing'):

        def read(path, text=text):
            raise laspy.errors.LaspyException(text)

        monkeypatch.setattr(laspy, 'read', read)
        with pytest.raises(
                ValueError,
                match=f'{text} \\(install the lazrs backend: pip install '
                'lazrs\\)$'):
            loader.transform(_results(bad))
    monkeypatch.undo()
    good = tmp_path / 'good.laz'
    _write_laz(str(good), np.zeros((3, 3)))
    results = _results(good)
    del results['lidar2ego']
    with pytest.raises(KeyError, match='lidar2ego'):
        loader.transform(results)
    with pytest.raises(ValueError, match='lidar2ego'):
        loader.transform(
            dict(_results(good), lidar2ego=np.full((4, 4), np.inf)))
    with pytest.raises(KeyError, match='lidar_path'):
        loader.transform(dict(lidar2ego=INFO_LIDAR2EGO, token='t'))
    assert repr(loader) == "PaverLoadB2DPoints(coord_type='LIDAR')"
