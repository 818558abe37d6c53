# PAVER pretraining of VAD-Base's BEV encoder for hustvl/VAD's config as it
# is at HEAD (projects/configs/VAD/VAD_base_e2e.py normalises ImageNet RGB,
# to_rgb=True; the paper and VAD's released weights use BGR std 1, which
# paver_vad-base_4xb4-cosine-20e_nus.py keeps). Same recipe otherwise.
_base_ = ['./paver_vad-base_4xb4-cosine-20e_nus.py']

# BGR-loaded images flipped to RGB, then VAD's img_norm_cfg at HEAD.
model = dict(
    data_preprocessor=dict(
        mean=[123.675, 116.28, 103.53],
        std=[58.395, 57.12, 57.375],
        bgr_to_rgb=True))
