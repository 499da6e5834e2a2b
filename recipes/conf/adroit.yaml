# The paper's Adroit protocol (Lift3D, CVPR 2025, Sec. 4.1; Tables 4 and 6):
#   minari download D4RL/door/expert-v2          # once (or data.download=true)
#   python recipes/bc_adroit.py env.task=door     # hammer, door, pen (relocate also works)
# Demos: 100 recorded expert episodes (Minari D4RL/{task}/expert-v2) of 100 steps, replayed
# in the env and rendered (lift3d_rl.data.demos.minari), imported on first use. CLIP ViT-B/32
# lifted to 3D, LoRA; Adam (0.9, 0.999), lr 1e-3, cosine schedule with 10 % linear warm-up,
# 100 epochs, batch 16; 25 evaluation rollouts every 10 epochs on the task's horizon
# (envs/adroit.yaml: 200 steps, pen 100), success = the env's `success` flag at any step.
# pretrained=true needs the CLIP weights in the local timm/HF cache or
# policy.encoder.checkpoint=<state dict file>; nothing is downloaded but the demos.
defaults:
  - bc_schema
  - env: adroit               # recipes/conf/env/adroit.yaml = envs/adroit.yaml's env
  - _self_

env:
  task: door

policy:
  encoder:
    name: lift3d
    backbone: clip_vit_b32
    pretrained: true
    num_tokens: 128
    update: lora
    lora:                     # the paper preset's model (paper.yaml; docs/models.md)
      rank: 2
      alpha: 1.0
      rslora: true
      dropout: 0.25
      targets: qkv_separate
      train_extra: [qkv_bias, cls_token, cls_pos, norm]
    class_token: new
  head:
    name: bn_mlp              # BatchNorm over [CLS, joint angles] (radians), then the MLP
    hidden: [256, 256, 256]

data:
  root: data/demos            # Adroit datasets go to data/demos/adroit/<task>_...
  train_episodes: 100
  val_episodes: 5
  episode_steps: null         # null: envs/adroit.yaml demos.steps (100)
  source: null                # null: D4RL/{task}/expert-v2
  download: false             # true: fetch a missing Minari dataset (needs internet)

optim:
  lr: 1.0e-3
  betas: [0.9, 0.999]
  weight_decay: 0.0
  schedule: cosine
  warmup_fraction: 0.1
  grad_clip: null
  batch_size: 16
  epochs: 100

eval:
  every_epochs: 10
  episodes: 25
  num_envs: 1
  stop_on_success: true
  videos: 2

logger:
  backend: csv
  exp_name: adroit

run_dir: null

hydra:
  job:
    chdir: false
  run:
    dir: ${lift3d_output_dir:${run_dir},${resume},runs/${logger.exp_name}/${now:%Y-%m-%d_%H-%M-%S-%f}}
  sweep:
    dir: runs/${logger.exp_name}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
