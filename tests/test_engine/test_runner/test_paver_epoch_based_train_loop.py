"""PaverEpochBasedTrainLoop: a run resumed from an iteration checkpoint sees
exactly the batches of the uninterrupted run and ends where it ends."""
import os.path as osp

import pytest
import torch
from mmengine.dataset import BaseDataset
from mmengine.model import BaseModel
from mmengine.registry import DATASETS, MODELS
from mmengine.runner import Runner

import projects.paver.datasets  # noqa: F401  (registers the sampler)
import projects.paver.engine  # noqa: F401  (registers the loop)
from projects.paver.datasets.samplers import split_epoch_index
from projects.paver.transfer import allow_runner_checkpoints

SEEN = []


@DATASETS.register_module(force=True)
class _IndexDataset(BaseDataset):
    """Ten samples; returns (sample index, epoch) decoded from the index."""

    def load_data_list(self):
        return [dict(i=i) for i in range(10)]

    def __getitem__(self, idx):
        epoch, i = split_epoch_index(idx, len(self))
        return dict(inputs=torch.tensor([float(i), float(epoch)]))


@MODELS.register_module(force=True)
class _RecordingModel(BaseModel):

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))

    def forward(self, inputs, mode='loss'):
        batch = torch.stack(inputs)
        SEEN.append([tuple(int(v) for v in row) for row in batch])
        return dict(loss=(self.w * batch[:, 0]).sum()**2 + self.w.sum())


def _runner(work_dir, max_iters_before_stop=None, resume=False):
    cfg = dict(
        model=dict(type='_RecordingModel'),
        work_dir=str(work_dir),
        train_dataloader=dict(
            batch_size=2,
            num_workers=0,
            sampler=dict(type='PaverEpochSampler', shuffle=True, seed=7),
            collate_fn=dict(type='pseudo_collate'),
            dataset=dict(type='_IndexDataset', lazy_init=False)),
        optim_wrapper=dict(optimizer=dict(type='SGD', lr=0.01)),
        train_cfg=dict(type='PaverEpochBasedTrainLoop', max_epochs=2),
        default_hooks=dict(
            checkpoint=dict(type='CheckpointHook', interval=3,
                            by_epoch=False)),
        randomness=dict(seed=0),
        resume=resume,
        default_scope='mmdet3d')
    runner = Runner(**cfg)
    if max_iters_before_stop is not None:
        # Stand-in for a kill: the first run stops after 6 iterations.
        runner.train_loop._max_epochs = 2
        original = runner.train_loop.run_iter

        def run_iter(idx, batch):
            if runner.train_loop.iter >= max_iters_before_stop:
                raise KeyboardInterrupt
            original(idx, batch)

        runner.train_loop.run_iter = run_iter
    return runner


def test_resume_mid_epoch_continues_the_epoch(tmp_path):
    allow_runner_checkpoints()  # as tools/train.py: torch 2.13 safe loading
    SEEN.clear()
    _runner(tmp_path / 'full').train()
    full = list(SEEN)
    assert len(full) == 10  # 2 epochs x 5 batches

    SEEN.clear()
    with pytest.raises(KeyboardInterrupt):
        _runner(tmp_path / 'cut', max_iters_before_stop=7).train()
    assert osp.isfile(tmp_path / 'cut' / 'iter_6.pth')
    first = list(SEEN)  # 7 batches: iterations 1..7, the 7th not saved
    SEEN.clear()
    runner = _runner(tmp_path / 'cut', resume=True)
    runner.train()
    resumed = list(SEEN)
    # Resumed from iter_6: batch 2 of epoch 2 onwards, 4 batches, no more.
    assert runner.train_loop.iter == 10
    assert resumed == full[6:]
    assert first == full[:7]
    # Epochs differ in order and carry their epoch number.
    assert {e for batch in full[:5] for _, e in batch} == {0}
    assert {e for batch in full[5:] for _, e in batch} == {1}
