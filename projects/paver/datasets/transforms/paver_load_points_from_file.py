"""mmdet3d's ``LoadPointsFromFile`` with an error that names a bad file."""
import io

import numpy as np
from mmengine.fileio import get

from mmdet3d.datasets.transforms import LoadPointsFromFile
from mmdet3d.registry import TRANSFORMS


@TRANSFORMS.register_module()
class PaverLoadPointsFromFile(LoadPointsFromFile):
    """``LoadPointsFromFile`` that refuses a sweep whose size does not fit.

    A ``.bin`` sweep holds ``load_dim`` float32 values per point; a file
    whose size is not a multiple of ``4 * load_dim`` bytes (a remainder of
    whole floats or of a few bytes) is truncated or of another layout
    (numpy would report only "cannot reshape" or "buffer size must be a
    multiple of element size"). A ``.npy`` sweep is read as the array it
    holds (mmdet3d 1.x reads the fetched bytes of any file as raw float32,
    so a ``.npy`` file's header would become points).

    Required Keys:

    - lidar_points (dict): ``lidar_path`` (str).

    Added Keys:

    - points (LiDARPoints): as ``LoadPointsFromFile``.

    Args:
        **kwargs: As for ``LoadPointsFromFile``.

    Raises:
        ValueError: naming the file, its size and ``load_dim``, and the
            sample token when the results carry one.
    """

    def _size_error(self, pts_filename: str, nbytes: int) -> ValueError:
        return ValueError(
            f'{pts_filename}: {nbytes} bytes is not a whole number of '
            f'points of load_dim={self.load_dim} float32 values '
            f'({4 * self.load_dim} bytes each); the file is truncated or '
            'has another layout')

    def _load_points(self, pts_filename: str) -> np.ndarray:
        try:
            pts_bytes = get(pts_filename, backend_args=self.backend_args)
        except ConnectionError:  # mmdet3d then reads the local file
            points = super()._load_points(pts_filename)
        else:
            if not pts_filename.endswith('.npy'):
                # The size is checked on the bytes: np.frombuffer refuses a
                # remainder of 1-3 bytes without naming the file.
                if len(pts_bytes) % (4 * self.load_dim):
                    raise self._size_error(pts_filename, len(pts_bytes))
                return np.frombuffer(pts_bytes, dtype=np.float32)
            # mmdet3d reads fetched .npy bytes with np.frombuffer, its
            # header included; np.load reads the array.
            points = np.load(io.BytesIO(pts_bytes), allow_pickle=False)
        if points.size % self.load_dim:
            raise self._size_error(pts_filename, points.nbytes)
        return points

    def transform(self, results: dict) -> dict:
        try:
            return super().transform(results)
        except ValueError as err:
            token = results.get('token')
            if token is None or str(token) in str(err):
                raise
            raise ValueError(f'sample {token}: {err}') from None

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(load_dim={self.load_dim}, '
                f'use_dim={self.use_dim}, coord_type={self.coord_type!r})')
