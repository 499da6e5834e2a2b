# @package _global_
# 2D baseline "CLIP (ViT-base)": OpenAI CLIP ViT-B/32 on the 224x224 RGB camera image,
# frozen (the representation-evaluation protocol; policy.encoder.update=lora|full to tune).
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
  method: clip
  encoder:
    name: image_vit
    backbone: clip_vit_b32
    pretrained: true
    update: frozen
  head:
    name: bn_mlp               # the official VisionGuidedBatchNormMLP head
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 256              # train_metaworld.yaml: "256 for 2d encoders"
