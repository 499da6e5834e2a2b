# @package _global_
# 2D baseline R3M: ResNet-50 on the 224x224 RGB image, frozen. pretrained=true downloads the
# public copy TorchRL hosts (pytorch.s3.amazonaws.com/models/rl/r3m/r3m_50.pt) into torch.hub's
# cache ($TORCH_HOME); or a local file: R3M_CHECKPOINT=/path/to/r3m/model.pt (environment
# variable, so one sweep can run R3M and VC-1) or policy.encoder.checkpoint=/path/to/model.pt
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
  method: r3m
  encoder:
    name: r3m
    backbone: resnet50
    pretrained: true
    checkpoint: ${oc.env:R3M_CHECKPOINT,null}
    update: frozen
  head:
    name: bn_mlp               # the official VisionGuidedBatchNormMLP head
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 256              # train_metaworld.yaml: "256 for 2d encoders"
