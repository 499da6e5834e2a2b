# Ablation (paper Tables 2 and 5): parameter update strategy of the backbone (LoRA / frozen / full fine-tuning).
# Lift3D (CLIP) on the paper's ablation tasks assembly and box-close, 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_update -m
#   python recipes/summarize.py runs/sweep_update --out results/update
# CPU-sized: add +method=lift3d_tiny (random-init tiny ViT) and e.g. env.task=button-press.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_update

hydra:
  sweeper:
    params:
      policy.encoder.update: lora,frozen,full
      env.task: assembly,box-close
      env.camera: corner,corner2
      seed: 0,1,2
