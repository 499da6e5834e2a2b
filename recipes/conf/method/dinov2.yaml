# @package _global_
# 2D baseline: DINOv2 ViT-B/14 on the 224x224 RGB camera image, frozen.
env:
  render_rgb: true
  image_size: 224
  # Fully lit frames like the paper's (skybox, shadows, reflections, MSAA): the fast mode
  # leaves ~40% of the 224x224 corner frame black and is out of the pretrained encoders'
  # image distribution; env.fast_rgb=true renders ~8x faster on a CPU.
  fast_rgb: false
data:
  store_pixels: true
policy:
  method: dinov2
  encoder:
    name: image_vit
    backbone: dinov2_vit_b14
    pretrained: true
    update: frozen
  head:
    name: bn_mlp               # the official VisionGuidedBatchNormMLP head
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 256              # train_metaworld.yaml: "256 for 2d encoders"
