# Stage 1 on a CPU, offline: python recipes/pretrain_mae.py (budget: 10 minutes on 2 cores;
# estimated ~5 min on an idle machine from the measured parts: ~0.2 s per lit 224 px frame,
# ~0.3 s per batch-32 step; on the shared machine it was built on, 5-6x slower).
# Renders its own frames (4 MetaWorld tasks, 2 cameras, lit RGB + depth + segmentation along
# scripted-expert rollouts, 1 frame in 9: 552 frames), then trains LoRA adapters on the
# random-init tiny ViT and a small depth decoder with simulator affordance masking
# (r = 75 %) and distillation. The tiny ViT has no pretrained prior: this shows the
# pipeline, not the gain.
defaults:
  - pretrain_schema
  - _self_

frames:
  source: metaworld
  root: data/frames
  tasks: [button-press, drawer-open, reach, hammer]
  cameras: [corner, corner2]
  image_size: 224
  every: 9
  train_episodes: 2
  val_episodes: 1

affordance:
  source: sim                 # sim | clip | random

mae:
  backbone: tiny
  pretrained: false
  lora:
    rank: 4
    alpha: 8.0
  mask_ratio: 0.75
  target: depth               # depth | rgb | rgb+depth
  distill: true
  depth_norm: image
  max_depth: 3.0
  decoder_dim: 128
  decoder_depth: 2
  decoder_heads: 4

optim:
  lr: 1.0e-3
  weight_decay: 0.0
  schedule: cosine
  warmup_fraction: 0.05
  grad_clip: 1.0
  batch_size: 32
  epochs: 25

eval:
  every_epochs: 5
  grid_frames: 4

logger:
  backend: csv
  exp_name: mae

seed: 0
device: cpu
torch_threads: 1
run_dir: null

hydra:
  job:
    chdir: false
  run:
    dir: ${lift3d_output_dir:${run_dir},${resume},runs/${logger.exp_name}/${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: runs/${logger.exp_name}/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
