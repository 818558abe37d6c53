"""The demo writers and the dataset converters import without torch or
OpenMMLab, so a user can render the demo and convert data before (or
without) installing the training stack."""
import json
import subprocess
import sys

MODULES = ('projects.paver.structures.carla_frames',
           'projects.paver.demo.lidar_raycast',
           'projects.paver.demo.camera_render',
           'projects.paver.demo.b2d_writer', 'projects.paver.demo',
           'projects.paver.dataset_converters.b2d_converter',
           'projects.paver.dataset_converters')
HEAVY = ('torch', 'mmdet3d', 'mmdet', 'mmcv', 'mmengine', 'nuscenes')

# One fresh interpreter imports the modules one after the other and records,
# after each, which heavy packages are loaded.
_CODE = '''
import importlib, json, sys
loaded = {}
for name in %r:
    importlib.import_module(name)
    loaded[name] = [m for m in %r if m in sys.modules]
print(json.dumps(loaded))
''' % (MODULES, HEAVY)


def test_import_pulls_in_no_torch_or_openmmlab():
    out = subprocess.run([sys.executable, '-c', _CODE],
                         check=True,
                         capture_output=True,
                         text=True)
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert list(loaded) == list(MODULES)
    assert loaded == {name: [] for name in MODULES}
