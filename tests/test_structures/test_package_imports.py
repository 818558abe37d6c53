"""The package root and its plain-data parts import without OpenMMLab, and
the shared conventions are defined in one place, as docs/method.md states
them."""
import glob
import os.path as osp
import re
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import PROJECT_ROOT

LIGHT_MODULES = ('projects.paver', 'projects.paver.structures',
                 'projects.paver.structures.conventions')


def test_import_pulls_in_no_openmmlab():
    """One fresh interpreter imports each light module in turn and names the
    first that pulls in a heavy package."""
    code = (f'import importlib, sys\n'
            f'for name in {LIGHT_MODULES!r}:\n'
            '    importlib.import_module(name)\n'
            "    heavy = [m for m in ('mmdet3d', 'mmdet', 'mmcv', 'mmengine')"
            ' if m in sys.modules]\n'
            '    assert not heavy, (name, heavy)\n')
    proc = subprocess.run([sys.executable, '-c', code],
                          cwd=PROJECT_ROOT,
                          capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_evidence_codes_are_those_of_the_method_page():
    from projects.paver.structures import (EVIDENCE_NAMES, FREE, OCCUPIED,
                                           UNKNOWN)
    with open(osp.join(PROJECT_ROOT, 'docs', 'method.md')) as f:
        stated = dict(
            re.findall(r'`(UNKNOWN|FREE|OCCUPIED) = (\d+)`', f.read()))
    assert stated == dict(UNKNOWN='0', FREE='1', OCCUPIED='2')
    codes = dict(UNKNOWN=UNKNOWN, FREE=FREE, OCCUPIED=OCCUPIED)
    assert {k: str(v) for k, v in codes.items()} == stated
    # Each code indexes its own name (the figures' legends read them so).
    assert [EVIDENCE_NAMES[c]
            for c in codes.values()] == [k.lower() for k in codes]


def test_occ3d_ignore_label_is_the_method_pages():
    """Cells outside Occ3D's range carry the label docs/method.md gives
    (a user's own label files must use the same)."""
    from projects.paver.structures.occupancy import OCC3D_IGNORE
    with open(osp.join(PROJECT_ROOT, 'docs', 'method.md')) as f:
        stated = re.findall(r'get label (\d+) and both masks False',
                            ' '.join(f.read().split()))
    assert stated == [str(OCC3D_IGNORE)] == ['255']


def test_camera_orders_are_defined_once():
    """Bench2DriveZoo's order is VAD's with front-left and front-right
    swapped, and no other module of the package or the tools spells out a
    six-camera order of its own."""
    from projects.paver.structures import B2D_CAMERA_ORDER, VAD_CAMERA_ORDER
    swapped = list(VAD_CAMERA_ORDER)
    swapped[1], swapped[2] = swapped[2], swapped[1]
    assert tuple(swapped) == B2D_CAMERA_ORDER
    assert len(set(VAD_CAMERA_ORDER)) == 6
    literal = re.compile(r"'CAM_FRONT',\s*'CAM_FRONT_(?:LEFT|RIGHT)',\s*"
                         r"'CAM_FRONT_(?:LEFT|RIGHT)'")
    conventions = osp.join(PROJECT_ROOT, 'projects', 'paver', 'structures',
                           'conventions.py')
    files = glob.glob(
        osp.join(PROJECT_ROOT, 'projects', '**', '*.py'),
        recursive=True) + glob.glob(
            osp.join(PROJECT_ROOT, 'tools', '**', '*.py'), recursive=True)
    copies = []
    for path in sorted(files):
        with open(path) as f:
            if literal.search(f.read()):
                copies.append(osp.relpath(path, PROJECT_ROOT))
    assert copies == [osp.relpath(conventions, PROJECT_ROOT)]


def test_nominal_lidar2ego_is_a_read_only_rigid_transform():
    """LiDAR +y is ego forward (+x), the sensor 0.94 m ahead of the rear
    axle and 1.84 m up; the array cannot be edited in place."""
    from projects.paver.structures import NOMINAL_LIDAR2EGO as T
    rot = T[:3, :3]
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(T @ [0., 1., 0., 0.], [1., 0., 0., 0.])
    np.testing.assert_allclose(T @ [0., 0., 0., 1.], [0.94, 0., 1.84, 1.])
    np.testing.assert_array_equal(T[3], [0., 0., 0., 1.])
    with pytest.raises(ValueError):
        T[0, 0] = 5.  # read-only
