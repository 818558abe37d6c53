"""Command lines of tools/analysis/frozen_interventions.py and evidence_probes.py
(the end-to-end runs need a model and data; see their docstrings)."""
import importlib.util
import os.path as osp
import sys

import pytest

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))


def _load(name: str):
    path = osp.join(ROOT, 'tools', 'analysis', f'{name}.py')
    spec = importlib.util.spec_from_file_location(f'_tool_{name}', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_frozen_interventions_args(monkeypatch):
    tool = _load('frozen_interventions')
    monkeypatch.setattr(sys, 'argv', [
        'x', 'cfg.py', 'ckpt.pth', '--interventions', 'zero_context',
        'cross_scene', '--num-bootstrap', '50'])
    args = tool.parse_args()
    assert args.interventions == ('correct', 'zero_context', 'cross_scene')
    assert args.num_bootstrap == 50 and args.bootstrap_unit == 'scene'
    monkeypatch.setattr(sys, 'argv', ['x', 'missing_cfg.py', 'ckpt.pth'])
    with pytest.raises(FileNotFoundError, match='missing_cfg.py'):
        tool.main()


def test_evidence_probes_args(monkeypatch):
    tool = _load('evidence_probes')
    monkeypatch.setattr(sys, 'argv', ['x', 'cfg.py', 'random', 'a/epoch_20.pth'])
    args = tool.parse_args()
    assert args.names == ['random', 'epoch_20']
    assert args.ring_radius == 3.0 and args.max_cells == 400
    monkeypatch.setattr(sys, 'argv', ['x', 'cfg.py', 'a/e.pth', 'b/e.pth'])
    assert tool.parse_args().names == ['A:e', 'B:e']
    monkeypatch.setattr(sys, 'argv', ['x', 'missing_cfg.py', 'random', 'random'])
    with pytest.raises(FileNotFoundError, match='missing_cfg.py'):
        tool.main()
