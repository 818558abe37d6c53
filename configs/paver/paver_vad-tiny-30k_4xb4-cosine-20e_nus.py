# The 30K head: 1x1 projector to 32 channels, 512 hidden units
# (256 + 8,224 + 18,944 + 1,026 = 28,450 parameters).
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']
model = dict(paver_head=dict(proj_channels=32, hidden_channels=512))
