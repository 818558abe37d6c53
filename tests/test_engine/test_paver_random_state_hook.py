"""PaverRandomStateHook: the state it keeps, pins, stores and restores.

The whole-run check (a resumed demo run equals the uninterrupted one) is in
tests/test_tools/test_train_test.py."""
import io
import random
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from projects.paver.engine.hooks import paver_random_state_hook as hook_mod
from projects.paver.engine.hooks.paver_random_state_hook import (
    RANDOM_STATE_KEY, PaverRandomStateHook, get_random_state,
    same_random_state, set_random_state)


def _draws() -> tuple:
    """One draw from each generator the hook keeps (numpy's Gaussian
    twice, so that its cached second value counts)."""
    return (random.random(), float(np.random.rand()), float(np.random.randn()),
            float(np.random.randn()), torch.rand(3).tolist())


class _Logger:

    def __init__(self) -> None:
        self.lines = []

    def info(self, msg: str) -> None:
        self.lines.append(('info', msg))

    def warning(self, msg: str) -> None:
        self.lines.append(('warning', msg))


def _runner(resume: bool = True):
    return SimpleNamespace(logger=_Logger(), _resume=resume)


def test_state_round_trip_and_weights_only_load():
    random.seed(1), np.random.seed(1), torch.manual_seed(1)
    np.random.randn()  # a cached Gaussian in the state
    state = get_random_state()
    first = _draws()
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=True)
    assert same_random_state(loaded, state)
    set_random_state(loaded)
    assert _draws() == first
    assert not same_random_state(get_random_state(), state)


def test_pins_the_state_between_iterations():
    torch.manual_seed(0)
    hook, runner = PaverRandomStateHook(), _runner(resume=False)
    hook.before_train_iter(runner, 0)  # first iteration: captured
    _draws()  # the iteration
    hook.after_train_iter(runner, 0)
    expected = _draws()  # what the next iteration draws
    hook.before_train_iter(runner, 1)  # nothing drawn in between
    assert _draws() == expected
    hook.after_train_iter(runner, 1)
    expected = _draws()
    _draws(), _draws()  # e.g. a new DataLoader iterator, a validation
    hook.before_train_iter(runner, 2)
    assert _draws() == expected


def test_checkpoint_state_is_restored_on_resume_only():
    torch.manual_seed(0)
    hook = PaverRandomStateHook()
    hook.before_train_iter(_runner(False), 0)
    _draws()
    hook.after_train_iter(_runner(False), 0)
    checkpoint = dict(meta=dict(iter=1))
    hook.before_save_checkpoint(_runner(False), checkpoint)
    saved = checkpoint[RANDOM_STATE_KEY]
    assert saved['per_rank'] is False and len(saved['states']) == 1
    expected = _draws()

    torch.manual_seed(123), np.random.seed(123), random.seed(123)
    resumed, runner = PaverRandomStateHook(), _runner(resume=True)
    resumed.after_load_checkpoint(runner, checkpoint)
    assert 'restored' in runner.logger.lines[-1][1]
    _draws()  # the resumed process's own draws before training goes on
    resumed.before_train_iter(runner, 1)
    assert _draws() == expected

    # load_from (no resume) starts a new run: its generators stay.
    loaded = PaverRandomStateHook()
    loaded.after_load_checkpoint(_runner(resume=False), checkpoint)
    torch.manual_seed(5)
    state = get_random_state()
    loaded.before_train_iter(_runner(resume=False), 0)
    assert same_random_state(get_random_state(), state)


def test_checkpoint_without_state_warns():
    hook, runner = PaverRandomStateHook(), _runner()
    hook.after_load_checkpoint(runner, dict(meta=dict(iter=2)))
    level, msg = runner.logger.lines[-1]
    assert level == 'warning' and 'holds no random state' in msg
    torch.manual_seed(5)
    state = get_random_state()
    hook.before_train_iter(runner, 2)
    assert same_random_state(get_random_state(), state)


def _other_rank_state() -> dict:
    keep = get_random_state()
    torch.manual_seed(99), np.random.seed(99), random.seed(99)
    other = get_random_state()
    set_random_state(keep)
    return other


@pytest.mark.parametrize('differ', [False, True])
def test_two_ranks(monkeypatch, differ):
    """Ranks with equal generators store one state (any rank count resumes
    it); ranks that differ (diff_rank_seed=True) store one per rank and
    restore only with the same number of processes."""
    torch.manual_seed(0)
    other = _other_rank_state() if differ else None
    gathered = []

    def gather(state):
        gathered.append(state)
        return [state, other if differ else state]

    monkeypatch.setattr(hook_mod, 'get_world_size', lambda: 2)
    monkeypatch.setattr(hook_mod, 'all_gather_object', gather)
    hook, runner = PaverRandomStateHook(), _runner(False)
    hook.before_train_iter(runner, 0)
    hook.after_train_iter(runner, 0)
    checkpoint = {}
    hook.before_save_checkpoint(runner, checkpoint)
    saved = checkpoint[RANDOM_STATE_KEY]
    assert saved['per_rank'] is differ
    assert len(saved['states']) == (2 if differ else 1)
    # Equal ranks are compared once; differing ones gathered every time.
    assert len(gathered) == (2 if differ else 1)
    if differ:
        assert 'same number of processes (2)' in runner.logger.lines[0][1]
        assert same_random_state(saved['states'][1], other)

    monkeypatch.setattr(hook_mod, 'get_rank', lambda: 1)
    resumed, runner = PaverRandomStateHook(), _runner()
    resumed.after_load_checkpoint(runner, checkpoint)
    resumed.before_train_iter(runner, 1)
    assert same_random_state(get_random_state(), saved['states'][-1])

    monkeypatch.setattr(hook_mod, 'get_world_size', lambda: 3)
    resumed, runner = PaverRandomStateHook(), _runner()
    resumed.after_load_checkpoint(runner, checkpoint)
    if differ:
        level, msg = runner.logger.lines[-1]
        assert level == 'warning' and '2 processes' in msg
        assert 'this run has 3' in msg and resumed._pinned is None
    else:
        assert same_random_state(resumed._pinned, saved['states'][0])
