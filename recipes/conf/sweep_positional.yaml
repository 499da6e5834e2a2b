# Ablation (paper Tables 2 and 5): lifted 2D positional embeddings vs newly learned ones.
# Lift3D (CLIP) on the paper's ablation tasks assembly and box-close, 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_positional -m
#   python recipes/summarize.py runs/sweep_positional --out results/positional
# CPU-sized: add +method=lift3d_tiny (random-init tiny ViT) and e.g. env.task=button-press.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_positional

hydra:
  sweeper:
    params:
      policy.encoder.positional_embedding: lifted,learned
      env.task: assembly,box-close
      env.camera: corner,corner2
      seed: 0,1,2
