# The README's main command: python recipes/bc_metaworld.py
# Offline, CPU, random-init tiny lifted ViT, one easy task. Collects its demos (25 + 5),
# trains, evaluates 25 rollouts and writes its results in about 3 minutes on 2 cores
# (measured: 2 min 44 s, 100 % success at epochs 3 and 6; budget: 20 minutes).
defaults:
  - bc_schema
  - env: metaworld            # the paper's env settings, then the CPU-sized overrides below
  - _self_

env:
  task: button-press
  camera: corner
  image_size: 128
  num_points: 512

policy:
  encoder:
    name: lift3d
    backbone: tiny            # random-init CLIP-style ViT, width 128, 2 blocks
    pretrained: false
    num_tokens: 32
    knn: 16
    update: full              # nothing pretrained to protect: train every weight
    pooling: cls
  head:
    name: mlp
    hidden: [256, 256]

data:
  root: data/demos
  train_episodes: 25
  val_episodes: 5

optim:
  lr: 3.0e-4
  schedule: constant
  warmup_fraction: 0.1
  grad_clip: 1.0
  batch_size: 16
  epochs: 6

eval:
  every_epochs: 3
  episodes: 25
  num_envs: 1
  stop_on_success: true
  videos: 2
  torch_threads: 1

logger:
  backend: csv
  exp_name: quickstart

seed: 0
device: cpu
torch_threads: 1            # one intra-op thread: the tiny model gains little from more, and
                            # OpenMP threads stall badly when the 2 cores are shared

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
