# @package _global_
# The paper's PointNet++ baseline as the official code ran it (pointnet_plus_plus_bnmlp.yaml):
# pointnet2_cls_ssg (SA 512/0.2/32 and 128/0.4/64, global 256-512-1024, FC 1024-512-256;
# 1.47 M parameters), per-cloud unit-sphere normalisation, the BatchNorm-MLP head, batch 16.
policy:
  method: pointnet2
  encoder:
    name: pointnet2
    pretrained: false
    normalize: unit_sphere
  head:
    name: bn_mlp
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 16
