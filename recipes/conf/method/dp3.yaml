# @package _global_
# Point-cloud baseline: the DP3 point encoder (LayerNorm MLP + max-pool + Linear/LayerNorm to 64), trained from scratch.
policy:
  encoder:
    name: dp3
    pretrained: false
