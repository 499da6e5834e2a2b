# Behaviour cloning on an imported recording (no simulator):
#   python recipes/bc_offline.py dataset=data/real/franka_pick
#   python recipes/bc_offline.py dataset=data/real/franka_pick +method=dp3 rotation_loss=false
#   python recipes/bc_offline.py dataset=... resume=runs/offline/2026-01-01_12-00-00
# Import the dataset first (python -m lift3d_rl.data.lerobot.recordings / import_zarr). The
# env settings (points, workspace box, state size) come from the dataset; the best
# checkpoint is the one with the lowest validation loss on the held-out episodes.
defaults:
  - offline_schema
  - _self_

dataset: ???

policy:
  encoder:
    name: lift3d
    backbone: tiny            # random-init CLIP-style ViT (CPU); pretrained presets: +method=...
    pretrained: false
    num_tokens: 32
    knn: 16
    update: full
  head:
    name: mlp
    hidden: [256, 256]

normalize_actions: true       # per-dimension stats stored with the dataset (and in checkpoints)
rotation_loss: false          # 6-D rotations: chordal SO(3) loss (pose layouts)
replay_episodes: 2            # held-out episodes plotted in replay.png

optim:
  lr: 3.0e-4
  warmup_fraction: 0.1
  grad_clip: 1.0
  batch_size: 16
  epochs: 50

eval:
  every_epochs: 5

logger:
  backend: csv
  exp_name: offline

seed: 0
device: cpu
torch_threads: 1
run_dir: null

hydra:
  job:
    chdir: false
  run:
    dir: ${lift3d_output_dir:${run_dir},${resume},runs/${logger.exp_name}/${now:%Y-%m-%d_%H-%M-%S-%f}}
  sweep:
    dir: runs/${logger.exp_name}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
