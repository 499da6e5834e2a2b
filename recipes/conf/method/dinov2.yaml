# @package _global_
# 2D baseline: DINOv2 ViT-B/14 on the 224x224 RGB camera image, frozen.
env:
  render_rgb: true
  image_size: 224
data:
  store_pixels: true
policy:
  encoder:
    name: image_vit
    backbone: dinov2_vit_b14
    pretrained: true
    update: frozen
