# @package _global_
# The paper's PointNet baseline as the official code ran it (lift3d/config/agent/pointnet_bnmlp.yaml):
# Qi et al.'s classification encoder (3x3 and 64x64 T-Nets, shared MLP 3-64-128-1024,
# max-pool, FC 1024-512-256; 3.46 M parameters), per-cloud unit-sphere normalisation
# (the official PointCloud.normalize), the BatchNorm-MLP head over [feature, robot state],
# batch 16 (train_metaworld.yaml: "16 for 3d encoders"). Trained from scratch.
policy:
  method: pointnet
  encoder:
    name: pointnet
    pretrained: false
    normalize: unit_sphere
  head:
    name: bn_mlp
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 16
