# @package _global_
# Lift3D with the lifted OpenAI CLIP ViT-B/32 (the paper's "Lift3D (CLIP)"), LoRA.
# Needs the CLIP weights in the local HF cache or policy.encoder.checkpoint=<file>.
policy:
  encoder:
    name: lift3d
    backbone: clip_vit_b32
    pretrained: true
    update: lora
