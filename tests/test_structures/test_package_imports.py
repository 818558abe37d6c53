"""The package root and its plain-data parts import without OpenMMLab."""
import subprocess
import sys

import pytest


@pytest.mark.parametrize('module', [
    'projects.paver', 'projects.paver.structures',
    'projects.paver.structures.conventions'
])
def test_import_pulls_in_no_openmmlab(module):
    code = (f'import {module}, sys; '
            "heavy = [m for m in ('mmdet3d', 'mmdet', 'mmcv', 'mmengine') "
            'if m in sys.modules]; '
            'assert not heavy, heavy')
    subprocess.run([sys.executable, '-c', code], check=True)


def test_conventions_are_the_single_source():
    from projects.paver.structures import (EVIDENCE_NAMES, FREE,
                                           NOMINAL_LIDAR2EGO, OCCUPIED,
                                           UNKNOWN, VAD_CAMERA_ORDER)
    assert (UNKNOWN, FREE, OCCUPIED) == (0, 1, 2)
    assert EVIDENCE_NAMES[OCCUPIED] == 'occupied'
    assert VAD_CAMERA_ORDER[:3] == ('CAM_FRONT', 'CAM_FRONT_RIGHT',
                                    'CAM_FRONT_LEFT')
    assert NOMINAL_LIDAR2EGO[0, 3] == 0.94 and NOMINAL_LIDAR2EGO[0, 1] == 1
    with pytest.raises(ValueError):
        NOMINAL_LIDAR2EGO[0, 0] = 5.  # read-only
