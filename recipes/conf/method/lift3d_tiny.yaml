# @package _global_
# Lift3D with the random-init tiny ViT (CPU runs; no pretrained prior to lift).
policy:
  encoder:
    name: lift3d
    backbone: tiny
    pretrained: false
    update: full
