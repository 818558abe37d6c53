# Ablation: no action-corridor masking (the head samples the unmasked BEV).
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']
model = dict(paver_head=dict(use_mask=False))
# The mask token gets no gradient here, which DDP must be told.
find_unused_parameters = True
