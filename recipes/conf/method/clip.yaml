# @package _global_
# 2D baseline "CLIP (ViT-base)": OpenAI CLIP ViT-B/32 on the 224x224 RGB camera image,
# frozen (the representation-evaluation protocol; policy.encoder.update=lora|full to tune).
env:
  render_rgb: true
  image_size: 224
data:
  store_pixels: true
policy:
  encoder:
    name: image_vit
    backbone: clip_vit_b32
    pretrained: true
    update: frozen
