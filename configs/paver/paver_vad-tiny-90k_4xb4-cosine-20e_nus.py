# The 90K head: 3x3 projector to 32 channels, 512 hidden units
# (256 + 73,760 + 18,944 + 1,026 = 93,986 parameters).
_base_ = ['./paver_vad-tiny_4xb4-cosine-20e_nus.py']
model = dict(
    paver_head=dict(proj_channels=32, proj_kernel_size=3, hidden_channels=512))
