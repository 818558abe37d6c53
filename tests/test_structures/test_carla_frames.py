"""CARLA's pose matrix, its camera intrinsics and the fixed frame changes,
each against a reference built another way (elementary rotations, the
definition of the field of view, the axes each matrix is documented to
map)."""
import numpy as np
import pytest

from projects.paver.structures import carla_frames as cf


def _rot(axis: int, deg: float) -> np.ndarray:
    """Right-hand-rule rotation about one coordinate axis, (3, 3)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [k for k in range(3) if k != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    if axis == 1:  # about y the cyclic order is (z, x)
        r = r.T
    return r


@pytest.mark.parametrize('pitch, roll, yaw', [(7.0, -12.0, 33.0),
                                              (-41.0, 25.0, -118.0),
                                              (80.0, 60.0, 170.0)])
def test_carla_matrix_is_yaw_then_pitch_then_roll(pitch, roll, yaw):
    """UE4's rotator: yaw about z, then pitch about y and roll about x, the
    last two with the left-handed frame's signs, R = Rz(yaw) Ry(-pitch)
    Rx(-roll); angles with all three nonzero so every term counts."""
    loc = (12.5, -3.25, 0.75)
    mat = cf.carla_matrix(loc, (pitch, roll, yaw))
    want = _rot(2, yaw) @ _rot(1, -pitch) @ _rot(0, -roll)
    assert mat.shape == (4, 4) and mat.dtype == np.float64
    np.testing.assert_allclose(mat[:3, :3], want, atol=1e-12)
    np.testing.assert_array_equal(mat[:3, 3], loc)
    np.testing.assert_array_equal(mat[3], [0, 0, 0, 1])


def test_carla_matrix_single_angles_turn_the_documented_axes():
    """Yaw +90 turns forward (+x) to the right (+y), pitch +90 turns it up
    (+z): the left-handed CARLA convention (x forward, y right, z up)."""
    forward = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        cf.carla_matrix((0, 0, 0), (0, 0, 90)) @ forward, [0, 1, 0, 0],
        atol=1e-12)
    np.testing.assert_allclose(
        cf.carla_matrix((0, 0, 0), (90, 0, 0)) @ forward, [0, 0, 1, 0],
        atol=1e-12)
    # A location is a translation of the local origin, nothing else.
    origin = np.array([0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(
        cf.carla_matrix((1.0, 2.0, 3.0), (30, 20, 10)) @ origin, [1, 2, 3, 1])


@pytest.mark.parametrize('width, height, fov', [(1600, 900, 70.0),
                                                (800, 600, 100.0)])
def test_carla_intrinsic_puts_the_field_of_view_on_the_image_borders(
        width, height, fov):
    """A ray at half the horizontal field of view off the axis lands on the
    left or right image border; the axis lands on the image centre."""
    k = cf.carla_intrinsic(width, height, fov)
    half = np.tan(np.radians(fov) / 2.0)
    for x, u_want in ((half, width), (-half, 0.0), (0.0, width / 2.0)):
        u, v, w = k @ np.array([x, 0.0, 1.0])
        assert u / w == pytest.approx(u_want, abs=1e-9)
        assert v / w == pytest.approx(height / 2.0, abs=1e-9)
    # Square pixels, no skew.
    assert k[0, 0] == k[1, 1] and k[0, 1] == 0 and k[1, 0] == 0
    np.testing.assert_array_equal(k[2], [0, 0, 1])


def test_fixed_frame_changes_map_the_documented_axes():
    """Each constant is a pure rotation (no translation) that maps the axes
    its comment names, and nothing else."""

    def axes(mat):
        return {
            name: tuple(mat[:3, :3] @ e)
            for name, e in zip('xyz', np.eye(3))
        }

    for mat in (cf.LEFT2RIGHT, cf.CAMERA_TO_UE4, cf.INFO_LIDAR_TO_RIGHT_HANDED,
                cf.LEFT_HANDED_TO_INFO_LIDAR):
        np.testing.assert_array_equal(mat[:3, 3], 0)
        np.testing.assert_array_equal(mat[3], [0, 0, 0, 1])
        assert not mat.flags.writeable
    # Mirror: y flips, x and z stay.
    assert axes(cf.LEFT2RIGHT) == dict(x=(1, 0, 0), y=(0, -1, 0), z=(0, 0, 1))
    # OpenCV camera (x right, y down, z optical) -> CARLA camera (x optical,
    # y right, z up).
    assert axes(cf.CAMERA_TO_UE4) == dict(
        x=(0, 1, 0), y=(0, 0, -1), z=(1, 0, 0))
    # Infos' LiDAR (x right, y forward) -> right-handed ego (x forward, y
    # left): a -90 degree yaw.
    assert axes(cf.INFO_LIDAR_TO_RIGHT_HANDED) == dict(
        x=(0, -1, 0), y=(1, 0, 0), z=(0, 0, 1))
    # CARLA LiDAR (x forward, y right) -> infos' LiDAR (y forward, x right).
    assert axes(cf.LEFT_HANDED_TO_INFO_LIDAR) == dict(
        x=(0, 1, 0), y=(1, 0, 0), z=(0, 0, 1))
