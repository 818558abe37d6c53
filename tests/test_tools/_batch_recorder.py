"""A test hook (imported by a config through custom_imports): it appends,
for every training iteration, the sample tokens, digests of the target
tensors, the lr and the logged losses (full precision) to
``<work_dir>/batches.jsonl`` (``batches.rank<r>.jsonl`` on rank r > 0)."""
import hashlib
import json
import os.path as osp

from mmengine.dist import get_rank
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
                _digest(s.gt_paver.risk_target) for s in samples),
            lr=runner.optim_wrapper.get_lr()['lr'][0],
            losses={
                k: float(v.detach()) if hasattr(v, 'detach') else float(v)
                for k, v in (outputs or {}).items()
            })
        rank = get_rank()
        name = 'batches.jsonl' if rank == 0 else f'batches.rank{rank}.jsonl'
        with open(osp.join(runner.work_dir, name), 'a') as f:
            f.write(json.dumps(record) + '\n')
