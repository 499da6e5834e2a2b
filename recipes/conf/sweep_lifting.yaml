# Ablation: how the 2D positional embeddings are lifted (models/lifting.py):
# position-keeping cube faces (default) vs the mirror-blind textbook faces vs newly learned
# PEs (pe=official: the official perspective views). Lift3D (CLIP) on assembly and
# box-close, 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_lifting -m
#   python recipes/summarize.py runs/sweep_lifting --out results/lifting
# CPU-sized (what docs/results/2026-12-20-lifted-pe-ablation.md reports): add
# +method=lift3d_tiny and e.g.
#   env.task=hammer,assembly seed=0 optim.epochs=6 eval.every_epochs=3
defaults:
  - paper
  - sweep: restartable
  - pe: position
  - _self_

logger:
  exp_name: sweep_lifting

hydra:
  sweeper:
    params:
      pe: position,mirror,learned
      env.task: assembly,box-close
      env.camera: corner,corner2
      seed: 0,1,2
