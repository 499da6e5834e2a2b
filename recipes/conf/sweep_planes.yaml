# Ablation (paper Tables 2 and 5): number of virtual planes (1 front, 2 front/back, 4 + left/right, 6 + top/bottom).
# Lift3D (CLIP) on the paper's ablation tasks assembly and box-close, 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_planes -m
#   python recipes/summarize.py runs/sweep_planes --out results/planes
# CPU-sized: add +method=lift3d_tiny (random-init tiny ViT) and e.g. env.task=button-press.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_planes

hydra:
  sweeper:
    params:
      policy.encoder.num_planes: 1,2,4,6
      env.task: assembly,box-close
      env.camera: corner,corner2
      seed: 0,1,2
