"""The demo scene generator and the nuScenes converter import without torch
or OpenMMLab, so a user can render the demo and convert data before (or
without) installing the training stack."""
import subprocess
import sys

import pytest


@pytest.mark.parametrize('module', [
    'projects.paver.demo', 'projects.paver.dataset_converters',
    'projects.paver.demo.lidar_raycast', 'projects.paver.demo.camera_render'
])
def test_import_pulls_in_no_torch_or_openmmlab(module):
    code = (f'import {module}, sys; '
            "heavy = [m for m in ('torch', 'mmdet3d', 'mmdet', 'mmcv', "
            "'mmengine', 'nuscenes') if m in sys.modules]; "
            'assert not heavy, heavy')
    subprocess.run([sys.executable, '-c', code], check=True)
