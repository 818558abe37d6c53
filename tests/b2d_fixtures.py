"""Session fixture of the built-in Bench2Drive demo clip.

Import the fixture into a test module (``from tests.b2d_fixtures import
b2d_demo  # noqa: F401``). The clip and its infos are written once under the
session's base temporary folder; a module that imports the fixture again
finds them on disk.
"""
import json
import os.path as osp

import pytest

B2D_DEMO_FRAMES = 3  # an interior frame with two neighbours


@pytest.fixture(scope='session')
def b2d_demo(tmp_path_factory) -> dict:
    """The demo clip (seed 0, B2D_DEMO_FRAMES frames at 10 Hz) and its infos
    from PAVER's converter.

    Returns dict(root, clip, meta, infos_train, infos_val): ``root`` is the
    Bench2Drive root, ``meta`` the writer's ground truth.
    """
    from projects.paver.dataset_converters.b2d_converter import convert_b2d
    from projects.paver.demo.b2d_writer import (CLIP, META_FILE,
                                                generate_b2d_demo_clip)
    base = tmp_path_factory.getbasetemp()
    root, infos = base / 'paver_b2d_demo', base / 'paver_b2d_demo_infos'
    if not (root / META_FILE).is_file():
        generate_b2d_demo_clip(
            str(root), seed=0, num_frames=B2D_DEMO_FRAMES, verbose=False)
    if not (infos / 'b2d_infos_val.pkl').is_file():
        convert_b2d(str(root), str(infos), [CLIP], [CLIP], verbose=False)
    with open(osp.join(root, META_FILE)) as f:
        meta = json.load(f)
    return dict(
        root=str(root),
        clip=CLIP,
        meta=meta,
        infos_train=str(infos / 'b2d_infos_train.pkl'),
        infos_val=str(infos / 'b2d_infos_val.pkl'))
