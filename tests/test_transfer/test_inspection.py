"""projects.paver.transfer.inspection: what a checkpoint is, its groups and
size, and the report the inspect tool prints."""
import os.path as osp
from collections import OrderedDict

import pytest
import torch

from projects.paver.transfer import (ENCODER_LAYERS, TRANSFORMER,
                                     export_encoder, format_inspection,
                                     inspect_checkpoint)
from tests.test_transfer._checkpoints import (CONFIG_STEM, encoder_state_dict,
                                              paver_checkpoint)


@pytest.fixture(scope='module')
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp('inspect')
    sd = encoder_state_dict('vad-tiny')
    out = dict(
        paver=str(d / 'epoch_20.pth'),
        export=str(d / 'enc.pth'),
        damaged=str(d / 'damaged.pth'),
        base=str(d / 'base.pth'))
    torch.save(paver_checkpoint(sd), out['paver'])
    export_encoder(out['paver'], out['export'], quiet=True)
    damaged = OrderedDict((k, v) for k, v in sd.items()
                          if not k.startswith(ENCODER_LAYERS + '1.'))
    damaged[TRANSFORMER + 'cams_embeds'] = torch.full((6, 256), float('nan'))
    torch.save(paver_checkpoint(damaged, ddp=False), out['damaged'])
    # A bare state dict (no 'state_dict' key) with DDP prefixes, VAD-Base.
    base = encoder_state_dict('vad-base', seed=3)
    torch.save(
        OrderedDict((f'module.{k}', v) for k, v in base.items()), out['base'])
    return out


def _report(path):
    return format_inspection(path, inspect_checkpoint(path))


def test_full_paver_checkpoint(files):
    info = inspect_checkpoint(files['paver'])
    assert info['kind'] == 'paver' and info['target'] == 'vad-tiny'
    assert info['top_level'] == [
        'meta', 'state_dict', 'optimizer', 'param_schedulers', 'message_hub'
    ]
    assert info['num_tensors'] == 411 + 4
    head_numel = 256 + 4096 + 16 + 5120
    assert info['table']['paver_head (not transferred)'] == (4, head_numel)
    assert info['table']['encoder'] == (78, 2_026_368)
    assert info['table']['img_backbone'][0] == 318  # BN buffers included
    assert all(not info['problems'][k]
               for k in ('missing', 'unexpected', 'mismatched', 'non_finite'))
    text = _report(files['paver'])
    assert 'full PAVER pretraining checkpoint' in text
    assert '100 rows (y) x 100 columns (x)' in text
    assert '3 layers, 1 feature level(s)' in text
    assert 'vad-tiny -> complete, all 411 encoder tensors match' in text
    assert f'config    : {CONFIG_STEM}' not in text  # only experiment name
    assert f'experiment: {CONFIG_STEM}_20250101_120000' in text
    assert 'epoch     : 2' in text and 'iter      : 3518' in text


def test_export(files):
    info = inspect_checkpoint(files['export'])
    assert info['kind'] == 'export' and info['target'] == 'vad-tiny'
    assert info['top_level'] == ['state_dict', 'meta']
    assert 'paver_head (not transferred)' not in info['table']
    assert sum(n for n, _ in info['table'].values()) == 411
    assert info['meta']['config_name'] == CONFIG_STEM
    text = _report(files['export'])
    assert 'PAVER encoder export' in text
    assert f'config    : {CONFIG_STEM}' in text
    assert f'source    : {osp.abspath(files["paver"])}' in text
    assert "img norm  : {'mean': [103.53" in text
    # The checkpoint's stored config has only the normalisation: the other
    # input rows are unknown, and BGR differs from VAD's config at HEAD.
    assert info['meta']['contract_check']['mismatched'] == ['img_norm']
    assert 'WARNING : 1 contract row(s) differ from hustvl/VAD' in text
    assert 'unknown : no pretraining config in the checkpoint for' in text


def test_damaged_checkpoint_lists_what_is_wrong(files):
    info = inspect_checkpoint(files['damaged'])
    assert info['kind'] == 'paver'
    assert info['spec'].num_layers == 3  # layers 0 and 2 remain
    assert info['target'] == 'vad-tiny'  # by the BEV size
    assert len(info['problems']['missing']) == 26
    assert [k for k, _ in info['non_finite']] == [TRANSFORMER + 'cams_embeds']
    text = _report(files['damaged'])
    assert 'NOT transferable as is: 26 missing, 1 non-finite' in text
    assert (ENCODER_LAYERS + '1.attentions.0.sampling_offsets.weight: '
            'shape [128, 512]') in text
    assert 'cams_embeds: 1536 NaN, 0 inf of 1536 values' in text


def test_bare_base_state_dict(files):
    info = inspect_checkpoint(files['base'])
    assert info['kind'] == 'encoder'  # encoder keys, no PAVER head
    assert info['top_level'] == ['<bare state dict>']
    spec = info['spec']
    assert (spec.bev_h, spec.bev_w, spec.num_layers,
            spec.num_levels) == (200, 200, 6, 4)
    assert spec.backbone_out_indices == (1, 2, 3)
    assert info['target'] == 'vad-base'
    assert len(info['problems']['matched']) == 499


def test_neither_and_unreadable(tmp_path):
    other = str(tmp_path / 'other.pth')
    torch.save(dict(state_dict=dict(weight=torch.ones(3)), meta=dict()), other)
    text = _report(other)
    assert 'neither: no transferable encoder key' in text
    assert 'weight (not transferred)' in text
    plain = str(tmp_path / 'plain.pth')
    torch.save(dict(hello=1), plain)
    assert inspect_checkpoint(plain)['kind'] == 'none'
    garbage = tmp_path / 'garbage.pth'
    garbage.write_bytes(b'not a checkpoint at all')
    with pytest.raises(ValueError, match='not a readable torch checkpoint'):
        inspect_checkpoint(str(garbage))
    with pytest.raises(FileNotFoundError, match='checkpoint not found'):
        inspect_checkpoint(str(tmp_path / 'missing.pth'))
