"""A test hook (imported by a config through custom_imports): it appends,
for every training iteration, the sample tokens and digests of the target
tensors to ``<work_dir>/batches.jsonl``."""
import hashlib
import json
import os.path as osp

from mmengine.hooks import Hook

from mmdet3d.registry import HOOKS


def _digest(tensor) -> str:
    return hashlib.sha256(tensor.numpy().tobytes()).hexdigest()[:16]


@HOOKS.register_module()
class PaverBatchRecorderHook(Hook):

    def after_train_iter(self,
                         runner,
                         batch_idx,
                         data_batch=None,
                         outputs=None) -> None:
        samples = data_batch['data_samples']
        record = dict(
            iter=runner.iter + 1,
            tokens=[s.metainfo['token'] for s in samples],
            epochs=[int(s.metainfo.get('epoch', -1)) for s in samples],
            action_centers=''.join(
                _digest(s.gt_paver.action_centers) for s in samples),
            risk_target=''.join(
                _digest(s.gt_paver.risk_target) for s in samples))
        with open(osp.join(runner.work_dir, 'batches.jsonl'), 'a') as f:
            f.write(json.dumps(record) + '\n')
