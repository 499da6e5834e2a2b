# @package _global_
# Point-cloud baseline: PointNet (shared MLP 3-64-128-256 + max-pool), trained from scratch.
policy:
  encoder:
    name: pointnet
    pretrained: false
