# @package _global_
# A small PointNet for CPU runs (shared MLP 3-64-128-256 + max-pool, 42 k parameters; no
# T-Nets, no FC head): NOT the paper's baseline (that is +method=pointnet). Fixed workspace
# box normalisation, the official BatchNorm-MLP head, batch 16.
policy:
  method: pointnet_lite
  encoder:
    name: pointnet_lite
    pretrained: false
    normalize: workspace
  head:
    name: bn_mlp
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 16
