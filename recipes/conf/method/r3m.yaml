# @package _global_
# 2D baseline R3M: ResNet-50 on the 224x224 RGB image, frozen. The weights come only from
# the official checkpoint file: R3M_CHECKPOINT=/path/to/r3m/model.pt (environment variable, so one
# sweep can run R3M and VC-1), or policy.encoder.checkpoint=/path/to/r3m/model.pt
env:
  render_rgb: true
  image_size: 224
data:
  store_pixels: true
policy:
  encoder:
    name: r3m
    backbone: resnet50
    pretrained: true
    checkpoint: ${oc.env:R3M_CHECKPOINT}
    update: frozen
