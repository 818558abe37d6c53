"""The ``genad`` target: GenAD's own checkpoint names, written out here from
its source (wzzheng/GenAD, commit b16667f), equal the export's; and an
encoder pretrained under another normalisation is flagged on its row."""
import re

import pytest
import torch
from mmengine.config import Config

from projects.paver.transfer import TARGETS, export_encoder
from projects.paver.transfer.contract import contract_from_paver_config
from tests.test_models.test_detectors.test_paver_vad_state_dict import (
    fpn_keys, resnet50_keys)
from tests.test_transfer._checkpoints import (encoder_state_dict,
                                              paver_checkpoint)
from tests.test_transfer.test_export import ROOT


def genad_bev_keys():
    """GenAD_config.py's encoder, module by module.

    * ``GenADHead(DETRHead)``: ``bev_embedding = nn.Embedding(bev_h *
      bev_w, embed_dims)``; DETRHead builds ``positional_encoding``
      (``LearnedPositionalEncoding``, num_feats 128, row/col_num_embed
      100) and ``transformer``.
    * ``GenADPerceptionTransformer``: ``level_embeds`` [num_feature_levels
      = 4 (default), 256], ``cams_embeds`` [num_cams = 6, 256],
      ``can_bus_mlp = Sequential(Linear(18, 128), ReLU, Linear(128, 256),
      ReLU)`` plus ``norm`` (can_bus_norm=True), ``encoder``; its
      ``reference_points``, ``map_reference_points``, ``decoder`` and
      ``map_decoder`` are not the encoder.
    * ``BEVFormerEncoder`` of 3 ``BEVFormerLayer``
      (``MyCustomBaseTransformerLayer``: ``attentions``, ``ffns``,
      ``norms``): ``TemporalSelfAttention(num_levels=1)`` with 8 heads, 4
      points, a queue of 2 (``sampling_offsets`` Linear(2 * 256, 2 * 8 *
      1 * 4 * 2)); ``SpatialCrossAttention`` with
      ``deformable_attention = MSDeformableAttention3D(num_points=8,
      num_levels=1)`` and ``output_proj``; mmcv FFN 256 -> 512 -> 256.
    """
    h = 'pts_bbox_head.'
    t = h + 'transformer.'
    keys = {
        h + 'bev_embedding.weight': (10000, 256),
        h + 'positional_encoding.row_embed.weight': (100, 128),
        h + 'positional_encoding.col_embed.weight': (100, 128),
        t + 'level_embeds': (4, 256),
        t + 'cams_embeds': (6, 256),
        t + 'can_bus_mlp.0.weight': (128, 18),
        t + 'can_bus_mlp.0.bias': (128, ),
        t + 'can_bus_mlp.2.weight': (256, 128),
        t + 'can_bus_mlp.2.bias': (256, ),
        t + 'can_bus_mlp.norm.weight': (256, ),
        t + 'can_bus_mlp.norm.bias': (256, ),
    }
    for n in range(3):
        p = f'{t}encoder.layers.{n}.'
        tsa = p + 'attentions.0.'
        sca = p + 'attentions.1.'
        msda = sca + 'deformable_attention.'
        keys.update({
            tsa + 'sampling_offsets.weight': (128, 512),
            tsa + 'sampling_offsets.bias': (128, ),
            tsa + 'attention_weights.weight': (64, 512),
            tsa + 'attention_weights.bias': (64, ),
            tsa + 'value_proj.weight': (256, 256),
            tsa + 'value_proj.bias': (256, ),
            tsa + 'output_proj.weight': (256, 256),
            tsa + 'output_proj.bias': (256, ),
            msda + 'sampling_offsets.weight': (128, 256),
            msda + 'sampling_offsets.bias': (128, ),
            msda + 'attention_weights.weight': (64, 256),
            msda + 'attention_weights.bias': (64, ),
            msda + 'value_proj.weight': (256, 256),
            msda + 'value_proj.bias': (256, ),
            sca + 'output_proj.weight': (256, 256),
            sca + 'output_proj.bias': (256, ),
            p + 'ffns.0.layers.0.0.weight': (512, 256),
            p + 'ffns.0.layers.0.0.bias': (512, ),
            p + 'ffns.0.layers.1.weight': (256, 512),
            p + 'ffns.0.layers.1.bias': (256, ),
        })
        for k in range(3):
            keys[f'{p}norms.{k}.weight'] = (256, )
            keys[f'{p}norms.{k}.bias'] = (256, )
    return keys


def genad_keys():
    """Backbone (mmdet ResNet-50, out_indices=(3,)) and neck (mmdet FPN,
    in_channels [2048], num_outs 1) are mmdet's, as in VAD."""
    keys = resnet50_keys()
    keys.update(fpn_keys([2048], 1))
    keys.update(genad_bev_keys())
    return keys


def _cfg_text(config: str) -> str:
    return Config.fromfile(f'{ROOT}/configs/paver/{config}').pretty_text


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    """A Tiny-size encoder pretrained (per its stored config) with GenAD's
    config, and the same tensors under the BGR-std-1 config."""
    d = tmp_path_factory.mktemp('genad')
    sd = encoder_state_dict('genad', seed=4)
    out = {}
    for name, config in (('genad', 'paver_genad_4xb4-cosine-20e_nus.py'),
                         ('bgr', 'paver_vad-tiny_4xb4-cosine-20e_nus.py')):
        path = str(d / f'{name}.pth')
        ckpt = paver_checkpoint(sd)
        ckpt['meta']['cfg'] = _cfg_text(config)
        torch.save(ckpt, path)
        out[name] = path
    return out, sd


def test_genad_target_keys_are_genads_own(sources, tmp_path):
    written_out = genad_keys()
    assert len(written_out) == 411
    assert dict(TARGETS['genad'].expected_keys()) == written_out
    assert TARGETS['genad'].revise_keys == ()  # GenAD's names are VAD's
    (srcs, sd) = sources
    out = str(tmp_path / 'genad_encoder.pth')
    meta = export_encoder(srcs['genad'], out, 'genad', quiet=True)
    exported = torch.load(out, weights_only=True)['state_dict']
    assert {k: tuple(v.shape) for k, v in exported.items()} == written_out
    assert all(torch.equal(v, sd[k]) for k, v in exported.items())
    assert meta['target'] == 'genad'


def test_genad_export_records_its_contract(sources, tmp_path):
    srcs, _ = sources
    out = str(tmp_path / 'genad_encoder.pth')
    meta = export_encoder(srcs['genad'], out, 'genad', quiet=True)
    contract = meta['contract']
    assert contract == dict(
        contract_from_paver_config(
            Config.fromstring(
                _cfg_text('paver_genad_4xb4-cosine-20e_nus.py'),
                '.py').to_dict()))
    assert contract['img_norm'] == dict(
        mean=[123.675, 116.28, 103.53],
        std=[58.395, 57.12, 57.375],
        to_rgb=True)
    assert (contract['bev_h'], contract['bev_w']) == (100, 100)
    assert contract['point_cloud_range'] == [-15., -30., -2., 15., 30., 2.]
    assert contract['img_padded_size'] == [640, 384]
    assert contract['camera_order'][:2] == ['CAM_FRONT', 'CAM_FRONT_RIGHT']
    assert meta['contract_check'] == dict(
        downstream='wzzheng/GenAD projects/configs/GenAD/GenAD_config.py',
        mismatched=[],
        unknown=[])
    back = torch.load(out, weights_only=True)
    from projects.paver.transfer import tensor_sha256
    assert meta['tensor_sha256'] == {
        k: tensor_sha256(v)
        for k, v in back['state_dict'].items()
    }


def test_bgr_pretrained_encoder_for_genad_is_flagged_on_the_norm_row(
        sources, tmp_path, capsys):
    srcs, _ = sources
    out = str(tmp_path / 'genad_encoder.pth')
    meta = export_encoder(srcs['bgr'], out, 'genad')
    printed = capsys.readouterr().out
    assert meta['contract_check']['mismatched'] == ['img_norm']
    assert re.search(
        r'WARNING : 1 contract row\(s\) differ from '
        r'wzzheng/GenAD', printed)
    assert ("img_norm: pretrained {'mean': [103.53, 116.28, 123.675], "
            "'std': [1.0, 1.0, 1.0], 'to_rgb': False}, downstream "
            "{'mean': [123.675, 116.28, 103.53]") in printed
