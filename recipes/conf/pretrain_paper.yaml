# Stage 1 as the paper describes it (Sec. 3.2): CLIP ViT-B/32 with LoRA, CLIP text-conditioned
# affordance (theta = 0.5), 75 % masking, depth target, visual-token distillation.
#   python recipes/pretrain_mae.py --config-name pretrain_paper
# The paper pretrains on 1 M Open X-Embodiment frames with depth (1 in 9): point
# frames.source=lerobot frames.path=<a LeRobot copy of such a subset> (frames.depth_key=...,
# frames.depth_scale=...). Offline, this preset renders the 15 MetaWorld benchmark tasks.
# Needs the CLIP weights (timm hub id for the backbone, HF id for the affordance model).
defaults:
  - pretrain_mae
  - _self_

frames:
  tasks: []                   # the 15 benchmark tasks
  train_episodes: 20
  val_episodes: 2
  every: 9

affordance:
  source: clip
  clip_model: openai/clip-vit-base-patch32
  threshold: 0.5

mae:
  backbone: clip_vit_b32
  pretrained: true
  lora:                       # the official stage-1 LoRA layout (lift3d_clip_base.pth):
    rank: 2                   # r = 2, alpha = 1, scale alpha / sqrt(r), dropout 0.25,
    alpha: 1.0                # separate adapters on q, k and v
    rslora: true
    dropout: 0.25
    targets: qkv_separate
  decoder_dim: 512            # MAE's decoder (He et al. 2022): 8 blocks of width 512
  decoder_depth: 8
  decoder_heads: 16

optim:
  lr: 1.5e-4
  weight_decay: 0.0           # Adam (L2), not AdamW: no decay on the adapters
  schedule: cosine
  warmup_fraction: 0.05
  batch_size: 256
  epochs: 100

eval:
  every_epochs: 5

logger:
  exp_name: mae_paper

device: cuda
torch_threads: null
