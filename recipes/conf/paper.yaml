# The paper's MetaWorld protocol (Lift3D, CVPR 2025):
#   python recipes/bc_metaworld.py --config-name paper env.task=assembly
# CLIP ViT-B/32 lifted to 3D, LoRA; Adam (0.9, 0.999), lr 1e-3 constant, 100 epochs,
# batch 16; 25 evaluation rollouts every 10 epochs. Report the best success rate over the
# evaluations (the paper's figure) and the last one (both are in summary.json).
# pretrained=true downloads OpenAI CLIP ViT-B/32 once from the Hugging Face hub
# (timm/vit_base_patch32_clip_224.openai, cached under $HF_HOME; HF_HUB_OFFLINE=1 = cache
# only). The official Lift3D stage-1 encoder instead: policy.encoder.backbone=lift3d_official_clip
# (jiayueru/Lift3d). A local file: policy.encoder.checkpoint=<file>.
defaults:
  - bc_schema
  - env: metaworld            # recipes/conf/env/metaworld.yaml = envs/metaworld.yaml's env
  - _self_
  - protocol: paper           # protocol=official: rollouts every 5 epochs (the official code)

env:
  task: button-press

# Model: what produced the paper's tables (the official code; docs/models.md "The paper preset").
policy:
  encoder:
    name: lift3d
    backbone: clip_vit_b32
    pretrained: true
    num_tokens: 128
    update: lora
    lora:                     # the official stage-2 LoRA (clip_loralib.apply_lora)
      rank: 2
      alpha: 1.0
      rslora: true            # scale alpha / sqrt(r) = 0.707
      dropout: 0.25
      targets: qkv_separate   # separate rank-2 adapters on q, k and v
      train_extra: [qkv_bias, cls_token, cls_pos, norm]   # set_trainable_params
    class_token: new          # Lift3dCLIP's own cls_token / cls_pos, trunc-normal std 0.02
  head:
    name: bn_mlp              # BatchNorm1d over [CLS, robot state] then the MLP (LIFT3D#7)
    hidden: [256, 256, 256]

data:
  train_episodes: 25
  val_episodes: 5

optim:
  lr: 1.0e-3
  betas: [0.9, 0.999]
  weight_decay: 0.0
  schedule: constant          # optim.schedule=cosine optim.warmup_fraction=0.1 (RLBench)
  warmup_fraction: 0.0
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
  exp_name: paper

# Outputs (config.yaml, checkpoints/, metrics.csv, success_rate.png, videos/, summary.json)
# go to hydra's run dir below (one per job in a -m sweep); run_dir=<dir> (or resume=<dir>)
# writes them there, hydra's own .hydra/ and log included: nothing lands elsewhere.
run_dir: null

hydra:
  job:
    chdir: false
  run:
    dir: ${lift3d_output_dir:${run_dir},${resume},runs/${logger.exp_name}/${now:%Y-%m-%d_%H-%M-%S-%f}}
  sweep:
    dir: runs/${logger.exp_name}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
