# @package _global_
# Lift3D with the lifted DINOv2 ViT-B/14 (the paper's "Lift3D (DINOV2)"), LoRA.
policy:
  method: lift3d_dinov2  # the paper's row in the results tables
  encoder:
    name: lift3d
    backbone: dinov2_vit_b14
    pretrained: true
    update: lora
