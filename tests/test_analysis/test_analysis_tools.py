"""Command lines of tools/analysis/ run as a user runs them, and the
argument handling of the package functions they call (the end-to-end runs
need a model and data; see test_frozen_runner.py and the tools' docs)."""
import os.path as osp
import subprocess
import sys

import pytest

from projects.paver.analysis.intervention_runner import intervention_names
from projects.paver.analysis.probe_runner import probe_names

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOLS = ('audit_targets', 'frozen_interventions', 'evidence_probes')


def _run(tool: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([
        sys.executable,
        osp.join(ROOT, 'tools', 'analysis', f'{tool}.py'), *args
    ],
                          capture_output=True,
                          text=True,
                          cwd=ROOT)


def test_frozen_interventions_rows():
    assert intervention_names(['zero_context', 'cross_scene'
                               ]) == ('correct', 'zero_context', 'cross_scene')
    assert intervention_names(['cross_scene', 'correct',
                               'cross_scene']) == ('correct', 'cross_scene')
    with pytest.raises(KeyError, match='nope'):
        intervention_names(['nope'])


def test_evidence_probes_names():
    assert probe_names(['random', 'a/epoch_20.pth']) == ['random', 'epoch_20']
    assert probe_names(['a/e.pth', 'b/e.pth']) == ['A:e', 'B:e']
    assert probe_names(['a/e.pth', 'b/e.pth'], ['x', 'y']) == ['x', 'y']
    with pytest.raises(ValueError, match='1 names for 2'):
        probe_names(['a', 'b'], ['x'])


@pytest.mark.parametrize('tool', TOOLS)
def test_tools_name_a_missing_config(tool):
    args = ['missing_cfg.py'] + {
        'audit_targets': [],
        'frozen_interventions': ['ckpt.pth'],
        'evidence_probes': ['random', 'random']
    }[tool]
    proc = _run(tool, *args)
    assert proc.returncode != 0
    assert 'FileNotFoundError' in proc.stderr
    assert 'missing_cfg.py' in proc.stderr
    usage = _run(tool, '--help')
    assert usage.returncode == 0 and '--cfg-options' in usage.stdout
