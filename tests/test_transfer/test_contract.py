"""projects.paver.transfer.contract: the numbers beyond the keys, read from
every PAVER config and compared with the downstream targets."""
import dataclasses
import os.path as osp

import pytest
from mmengine.config import Config

from projects.paver.transfer import TARGETS
from projects.paver.transfer.contract import (BGR_STD1, CONTRACT_NAMES,
                                              IMAGENET_RGB, compare_contracts,
                                              contract_from_paver_config,
                                              padded_size, soft_rows)
from tests.test_transfer.test_export import ROOT

# config -> (target, rows that differ from the target's downstream config)
PAIRS = {
    'paver_vad-tiny_4xb4-cosine-20e_nus.py': ('vad-tiny', ['img_norm']),
    'paver_vad-base_4xb4-cosine-20e_nus.py': ('vad-base', ['img_norm']),
    'paver_vad-tiny-rgb_4xb4-cosine-20e_nus.py': ('vad-tiny', []),
    'paver_vad-base-rgb_4xb4-cosine-20e_nus.py': ('vad-base', []),
    'paver_genad_4xb4-cosine-20e_nus.py': ('genad', []),
    # Tiny's encoder under GenAD: everything but the normalisation agrees.
    'paver_vad-tiny_1xb1-1e_paver-demo.py': ('genad', ['img_norm']),
}


def _contract(config: str):
    # As an export reads it: from the text a Runner checkpoint stores.
    cfg = Config.fromfile(osp.join(ROOT, 'configs', 'paver', config))
    return contract_from_paver_config(
        Config.fromstring(cfg.pretty_text, '.py').to_dict())


@pytest.mark.parametrize('config', sorted(PAIRS))
def test_every_row_is_read_from_the_pretraining_config(config):
    target, differ = PAIRS[config]
    contract = _contract(config)
    assert list(contract) == list(CONTRACT_NAMES)
    assert all(v is not None for v in contract.values()), contract
    assert compare_contracts(contract, TARGETS[target].contract()) == dict(
        mismatched=differ, unknown=[])


def test_a_changed_row_is_named():
    tiny = TARGETS['vad-tiny'].contract()
    wide = dict(tiny, point_cloud_range=[-51.2, -51.2, -5., 51.2, 51.2, 3.])
    order = dict(tiny, camera_order=tiny['camera_order'][::-1])
    assert compare_contracts(wide, tiny)['mismatched'] == ['point_cloud_range']
    assert compare_contracts(order, tiny)['mismatched'] == ['camera_order']
    assert compare_contracts(TARGETS['vad-base'].contract(),
                             tiny)['mismatched'] == [
                                 'bev_h', 'bev_w', 'num_layers', 'num_levels',
                                 'backbone_out_indices', 'fpn_in_channels',
                                 'fpn_num_outs', 'img_scale', 'img_padded_size'
                             ]
    # Config texts round floats; 1e-6 relative is the same number.
    close = dict(tiny, img_scale=0.4 + 1e-9)
    assert compare_contracts(close, tiny)['mismatched'] == []
    # ... inside lists and tuples as well (a range written as 51.2000001).
    pcr = [v * (1 + 1e-8) for v in tiny['point_cloud_range']]
    assert compare_contracts(dict(tiny, point_cloud_range=tuple(pcr)),
                             tiny)['mismatched'] == []
    # ... and inside dicts (the normalisation).
    norm = dict(
        tiny['img_norm'],
        mean=[v * (1 + 1e-8) for v in tiny['img_norm']['mean']])
    assert compare_contracts(dict(tiny, img_norm=norm),
                             tiny)['mismatched'] == []
    # A number against a text, a dict or number against a list: a
    # mismatch, not a crash.
    assert compare_contracts(dict(tiny, img_scale='0.4'),
                             tiny)['mismatched'] == ['img_scale']
    odd = dict(tiny, img_norm=list(tiny['img_norm']), num_levels=[1])
    assert compare_contracts(odd,
                             tiny)['mismatched'] == ['num_levels', 'img_norm']
    assert compare_contracts(tiny,
                             odd)['mismatched'] == ['num_levels', 'img_norm']
    unknown = dict(tiny, img_norm=None)
    assert compare_contracts(unknown, tiny) == dict(
        mismatched=[], unknown=['img_norm'])


def test_partial_config_leaves_rows_unknown():
    pre = dict(
        mean=list(BGR_STD1.mean), std=list(BGR_STD1.std), bgr_to_rgb=True)
    contract = contract_from_paver_config(
        dict(model=dict(data_preprocessor=pre)))
    assert contract['img_norm'] == dict(BGR_STD1.to_meta(), to_rgb=True)
    assert contract['bev_h'] is None and contract['img_scale'] is None
    # Without bgr_to_rgb: mmdet's Det3DDataPreprocessor default, BGR kept.
    del pre['bgr_to_rgb']
    contract = contract_from_paver_config(
        dict(model=dict(data_preprocessor=pre)))
    assert contract['img_norm'] == BGR_STD1.to_meta()
    assert contract_from_paver_config({})['img_norm'] is None
    # A scale-pad step without size_divisor pads as the transform does.
    import inspect

    from projects.paver.datasets.transforms import PaverMultiViewScalePad
    default = inspect.signature(
        PaverMultiViewScalePad).parameters['size_divisor'].default
    assert default == 32
    step = dict(type='PaverMultiViewScalePad', scale=0.4)
    rows = contract_from_paver_config(dict(train_pipeline=[step]))
    assert rows['img_padded_size'] == list(padded_size(0.4, default))
    # A mean without a std is no normalisation.
    del pre['std']
    assert contract_from_paver_config(
        dict(model=dict(data_preprocessor=pre)))['img_norm'] is None


def test_padded_size_and_norms():
    assert padded_size(0.4, 32) == (640, 384)
    assert padded_size(0.8, 32) == (1280, 736)
    assert padded_size(1.0, 32) == (1600, 928)
    with pytest.raises(dataclasses.FrozenInstanceError):
        BGR_STD1.to_rgb = True  # shared constants
    with pytest.raises(dataclasses.FrozenInstanceError):
        TARGETS['vad-tiny'].inputs.img_scale = 0.5
    # SPEC.md's numbers: the method's BGR std 1 and ImageNet RGB.
    assert BGR_STD1.to_meta() == dict(
        mean=[103.53, 116.28, 123.675], std=[1.0, 1.0, 1.0], to_rgb=False)
    assert IMAGENET_RGB.to_meta() == dict(
        mean=[123.675, 116.28, 103.53],
        std=[58.395, 57.12, 57.375],
        to_rgb=True)


def test_camera_order_follows_the_dataset_type():
    from projects.paver.structures import B2D_CAMERA_ORDER, VAD_CAMERA_ORDER
    for dataset_type, order in (('PaverNuScenesDataset', VAD_CAMERA_ORDER),
                                ('PaverB2DDataset', B2D_CAMERA_ORDER),
                                ('SomeOtherDataset', None)):
        cfg = dict(train_dataloader=dict(dataset=dict(type=dataset_type)))
        got = contract_from_paver_config(cfg)['camera_order']
        assert got == (list(order) if order else None), dataset_type


def test_soft_rows_read_both_layer_layouts():
    """The encoder layer's cfg is a dict in VAD's configs and a list of
    per-layer dicts in some others; the first layer's dropout is read."""
    backbone = dict(frozen_stages=1, norm_eval=True)

    def model(layers):
        return dict(
            img_backbone=backbone,
            pts_bbox_head=dict(
                transformer=dict(encoder=dict(transformerlayers=layers))))

    want = dict(frozen_stages=1, norm_eval=True, ffn_dropout=0.1)
    assert soft_rows(model(dict(ffn_dropout=0.1))) == want
    assert soft_rows(model([dict(ffn_dropout=0.1),
                            dict(ffn_dropout=0.3)])) == want
    assert soft_rows(model([])) == dict(want, ffn_dropout=None)
    assert soft_rows({}) == dict(
        frozen_stages=None, norm_eval=None, ffn_dropout=None)
