# @package _global_
# Point-cloud baseline: PointNet++ single-scale grouping (2 set-abstraction levels + global), trained from scratch.
policy:
  encoder:
    name: pointnet2
    pretrained: false
