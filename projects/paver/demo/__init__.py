"""PAVER's built-in demo: synthetic scenes in true nuScenes layout.

:func:`generate_demo_scene` (:mod:`.nuscenes_writer`) writes training and
validation scenes (tables, sensor files, CAN bus (:mod:`.can_bus_writer`)
and ground truth); the LiDAR (:mod:`.lidar_raycast`) and the cameras
(:mod:`.camera_render`) are ray-cast against each scene's one geometry
(:mod:`.scene_layout`: the original layout and seeded ones). numpy,
OpenCV and pyquaternion only: generating the demo needs neither torch nor
OpenMMLab. :func:`generate_b2d_demo_clip` (:mod:`.b2d_writer`) records the
original scene as a Bench2Drive clip (CARLA's raw left-handed layout).
"""
from .b2d_writer import generate_b2d_demo_clip
from .nuscenes_writer import generate_demo_scene

__all__ = ['generate_demo_scene', 'generate_b2d_demo_clip']
