# @package _global_
# DP3's point encoder alone (LayerNorm MLP 3-64-128-256, max-pool, Linear+LayerNorm to 64)
# under the official BatchNorm-MLP head, trained by plain BC like the representation
# baselines (batch 16). Not the paper's DP3 row: that is +method=dp3 (the diffusion policy).
policy:
  method: dp3_encoder
  encoder:
    name: dp3_encoder
    pretrained: false
    normalize: workspace
  head:
    name: bn_mlp
    hidden: [256, 256, 256]
    dropout: 0.0
optim:
  batch_size: 16
