# Ablation: the head sees only the sampled BEV feature, not [x, y, psi, v].
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']
model = dict(paver_head=dict(use_action_state=False))
