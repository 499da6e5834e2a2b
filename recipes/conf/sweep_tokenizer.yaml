# Ablation (paper Tables 2 and 5): 3D tokenizer stages (widths 192, 384, 768, 1536, projected to the backbone width).
# Lift3D (CLIP) on the paper's ablation tasks assembly and box-close, 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_tokenizer -m
#   python recipes/summarize.py runs/sweep_tokenizer --out results/tokenizer
# CPU-sized: add +method=lift3d_tiny (random-init tiny ViT) and e.g. env.task=button-press.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_tokenizer

hydra:
  sweeper:
    params:
      policy.encoder.tokenizer_stages: 1,2,3,4
      env.task: assembly,box-close
      env.camera: corner,corner2
      seed: 0,1,2
