# @package _global_
# Lift3D with the lifted OpenAI CLIP ViT-B/32 (the paper's "Lift3D (CLIP)"), LoRA.
# pretrained=true downloads timm/vit_base_patch32_clip_224.openai once (HF cache), or
# policy.encoder.checkpoint=<file>.
policy:
  method: lift3d_clip  # the paper's row in the results tables
  encoder:
    name: lift3d
    backbone: clip_vit_b32
    pretrained: true
    update: lora
