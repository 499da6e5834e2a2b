# @package _global_
# 2D baseline VC-1: MAE ViT-B/16 on the 224x224 RGB image, frozen. pretrained=true downloads
# pytorch_model.bin from the hub repo facebook/vc1-base (HF cache); or a local file:
# VC1_CHECKPOINT=/path/to/vc1_vitb.pth (environment variable, so one sweep can run R3M and
# VC-1) or policy.encoder.checkpoint=/path/to/vc1_vitb.pth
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
  method: vc1
  encoder:
    name: vc1
    backbone: vit_b16
    pretrained: true
    checkpoint: ${oc.env:VC1_CHECKPOINT,null}
    update: frozen
  head:
    name: bn_mlp               # the official VisionGuidedBatchNormMLP head
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 256              # train_metaworld.yaml: "256 for 2d encoders"
