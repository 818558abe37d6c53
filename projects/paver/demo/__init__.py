"""PAVER's built-in demo scene: one synthetic scene in true nuScenes layout.

:func:`generate_demo_scene` (:mod:`.nuscenes_writer`) writes the tables,
sensor files, CAN bus and ground truth; the LiDAR (:mod:`.lidar_raycast`)
and the cameras (:mod:`.camera_render`) are ray-cast against one geometry
(:mod:`.scene_layout`). numpy, OpenCV and pyquaternion only: generating the
demo needs neither torch nor OpenMMLab. :func:`generate_b2d_demo_clip`
(:mod:`.b2d_writer`) records the same scene as a Bench2Drive clip (CARLA's
raw left-handed layout).
"""
from .b2d_writer import generate_b2d_demo_clip
from .nuscenes_writer import generate_demo_scene

__all__ = ['generate_demo_scene', 'generate_b2d_demo_clip']
