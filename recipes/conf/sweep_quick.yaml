# A CPU-sized comparison on the quickstart settings (128x128 depth, 512 points, 6 epochs):
# the tiny lifted ViT against CPU-sized point-cloud baselines, one easy task, two cameras
# (the paper's PointNet and DP3 are +method=pointnet / +method=dp3; see reproduce_table6).
#   python recipes/bc_metaworld.py --config-name sweep_quick -m
#   python recipes/summarize.py runs/sweep_quick --out results/quick
defaults:
  - quickstart
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_quick

hydra:
  sweeper:
    params:
      +method: lift3d_tiny,pointnet_lite,pointnet2,dp3_encoder
      env.task: button-press
      env.camera: corner,corner2
      seed: 0
