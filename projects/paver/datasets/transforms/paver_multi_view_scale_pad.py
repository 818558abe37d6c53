"""VAD's multi-view image scaling and padding, with matching projections."""
from typing import Sequence

import mmcv
import numpy as np
from mmcv.transforms import BaseTransform

from mmdet3d.registry import TRANSFORMS


@TRANSFORMS.register_module()
class PaverMultiViewScalePad(BaseTransform):
    """Scale every view by one factor, then pad it to a multiple of a size.

    VAD-Tiny scales 1600 x 900 images by 0.4 to 640 x 360 and pads them to
    640 x 384; VAD-Base uses 0.8 (1280 x 720 -> 1280 x 736). Only the two pixel
    rows of the projection scale, ``lidar2img = diag(s, s, 1, 1) @ cam2img @
    lidar2cam``, as in VAD (scaling the depth row too would cancel in the
    divide by depth). Padding adds pixels at the bottom and right only, so the
    projection is unchanged by it; ``img_shape`` is the padded shape, which is
    what VAD's encoder normalises projected points by.

    Required keys: ``img`` (list of (H, W, 3) uint8/float arrays),
    ``cam2img`` (list of 3x3 or 4x4), ``lidar2cam`` (list of 4x4).

    Modified keys: ``img`` (list of (Hp, Wp, 3)), ``cam2img`` (list of 4x4,
    scaled), ``img_shape`` and ``pad_shape`` (list of (Hp, Wp)).

    Added keys: ``lidar2img`` (list of (4, 4) float64), ``scale_factor``
    (float), ``resize_img_shape`` (list of (Hs, Ws) before padding).

    Args:
        scale (float): Image scale factor (> 0).
        size_divisor (int): Pad height and width up to a multiple of this.
        pad_val (float): Value of the padded pixels.
        interpolation (str): mmcv interpolation for the resize.
    """

    def __init__(self,
                 scale: float = 0.4,
                 size_divisor: int = 32,
                 pad_val: float = 0.0,
                 interpolation: str = 'bilinear') -> None:
        if scale <= 0:
            raise ValueError(f'scale must be > 0, got {scale}')
        if size_divisor < 1:
            raise ValueError(f'size_divisor must be >= 1, got {size_divisor}')
        self.scale = float(scale)
        self.size_divisor = int(size_divisor)
        self.pad_val = pad_val
        self.interpolation = interpolation

    def transform(self, results: dict) -> dict:
        imgs: Sequence[np.ndarray] = results['img']
        if len(results['cam2img']) != len(imgs) or len(
                results['lidar2cam']) != len(imgs):
            raise ValueError(
                f'{len(imgs)} images but {len(results["cam2img"])} cam2img '
                'and '
                f'{len(results["lidar2cam"])} lidar2cam matrices')
        out_imgs, cam2imgs, lidar2imgs, resized = [], [], [], []
        pixel_scale = np.diag([self.scale, self.scale, 1.0, 1.0])
        for img, cam2img, lidar2cam in zip(imgs, results['cam2img'],
                                           results['lidar2cam']):
            h, w = img.shape[:2]
            new_wh = (int(w * self.scale + 0.5), int(h * self.scale + 0.5))
            img = mmcv.imresize(img, new_wh, interpolation=self.interpolation)
            resized.append(img.shape[:2])
            out_imgs.append(
                mmcv.impad_to_multiple(
                    img, self.size_divisor, pad_val=self.pad_val))
            intrinsic = np.eye(4)
            cam2img = np.asarray(cam2img, dtype=np.float64)
            intrinsic[:cam2img.shape[0], :cam2img.shape[1]] = cam2img
            cam2img_scaled = pixel_scale @ intrinsic
            cam2imgs.append(cam2img_scaled)
            lidar2imgs.append(
                cam2img_scaled @ np.asarray(lidar2cam, dtype=np.float64))
        results['img'] = out_imgs
        results['cam2img'] = cam2imgs
        results['lidar2img'] = lidar2imgs
        results['img_shape'] = [img.shape[:2] for img in out_imgs]
        results['pad_shape'] = list(results['img_shape'])
        results['resize_img_shape'] = resized
        results['scale_factor'] = self.scale
        return results

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(scale={self.scale}, '
                f'size_divisor={self.size_divisor}, pad_val={self.pad_val}, '
                f"interpolation='{self.interpolation}')")
