"""mmdet3d's ``LoadMultiViewImageFromFiles`` with errors that name a bad
image file."""
import os.path as osp
from typing import List, Tuple

import mmcv
from mmengine.fileio import get

from mmdet3d.datasets.transforms import LoadMultiViewImageFromFiles
from mmdet3d.registry import TRANSFORMS

# A complete JPEG stream ends with the EOI marker (trailing padding aside);
# OpenCV decodes a truncated one into a partly grey image without an error.
_JPEG_SOI, _JPEG_EOI = b'\xff\xd8', b'\xff\xd9'


@TRANSFORMS.register_module()
class PaverLoadMultiViewImageFromFiles(LoadMultiViewImageFromFiles):
    """``LoadMultiViewImageFromFiles`` that refuses unreadable images.

    Each camera image is checked before mmdet3d decodes it: a JPEG without
    its end-of-image marker (a truncated file) and any file that OpenCV
    cannot decode raise an error naming the file, the camera and the
    sample token (mmdet3d alone fails with "'NoneType' object has no
    attribute 'shape'" or silently pads a truncated JPEG with grey).

    Required Keys:

    - images (dict): per camera ``img_path`` (str), ``cam2img``,
      ``lidar2cam``.

    Added Keys: as ``LoadMultiViewImageFromFiles`` (``img``, ``img_shape``,
    ``filename``, ...).

    Args:
        **kwargs: As for ``LoadMultiViewImageFromFiles``.

    Raises:
        ValueError: naming the image file, its camera and the sample token.
    """

    def _image_error(self, results: dict, decode: bool) -> str:
        """The first bad image of the sample, described; '' if none.

        Without ``decode`` only the cheap byte check runs (on every
        sample); decoding is repeated only to name the file after mmdet3d
        failed.
        """
        token = results.get('token', '?')
        for cam, cam_item in results['images'].items():
            path = cam_item['img_path']
            where = f'{cam} image of sample {token}: {path}'
            if decode:
                data = get(path, backend_args=self.backend_args)
                head, tail, size = data[:2], data[-64:], len(data)
            else:
                head, tail, size = self._ends(path)
            if head == _JPEG_SOI and _JPEG_EOI not in tail:
                return (f'{where}: truncated JPEG ({size} bytes, no '
                        'end-of-image marker)')
            if decode and mmcv.imfrombytes(data, flag=self.color_type) is None:
                return f'{where}: not a readable image ({size} bytes)'
        return ''

    def _ends(self, path: str) -> Tuple[bytes, bytes, int]:
        """First 2 and last 64 bytes and the size of an image file: all the
        byte check needs, so a local file is not read twice per sample
        (mmdet3d reads it whole right after); other backends are read."""
        if self.backend_args is None and osp.isfile(path):
            size = osp.getsize(path)
            with open(path, 'rb') as f:
                head = f.read(2)
                f.seek(max(size - 64, 0))
                return head, f.read(), size
        data = get(path, backend_args=self.backend_args)
        return data[:2], data[-64:], len(data)

    def transform(self, results: dict) -> dict:
        error = self._image_error(results, decode=False)
        if error:
            raise ValueError(error)
        try:
            return super().transform(results)
        except AttributeError:  # mmcv returned None for an image
            error = self._image_error(results, decode=True)
            if not error:
                raise
        raise ValueError(error)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(num_views={self.num_views}, '
                f'color_type={self.color_type!r}, '
                f'to_float32={self.to_float32})')


__all__: List[str] = ['PaverLoadMultiViewImageFromFiles']
