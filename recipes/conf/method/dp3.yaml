# @package _global_
# The paper's DP3 row: 3D Diffusion Policy "following its original settings" (DP3's
# config/dp3.yaml): the DP3 point encoder + robot-state MLP on the last 2 steps condition a
# 1-D FiLM U-Net (512-1024-2048, 255 M parameters) that denoises 16-step action sequences
# (DDIM, 100 training / 10 inference steps, normalised to [-1, 1]); 8 actions are executed
# per prediction; an EMA of the weights is evaluated. DP3's optimisation: AdamW lr 1e-4,
# betas (0.95, 0.999), weight decay 1e-6, cosine schedule with 500 warm-up steps, batch 128,
# 3000 epochs, rollouts every 200 epochs. Needs a GPU; +method=dp3_encoder is the encoder
# alone under the BatchNorm-MLP head.
policy:
  method: dp3
  name: diffusion
  use_robot_state: true
  encoder:
    name: dp3_encoder
    pretrained: false
    normalize: workspace
  diffusion:
    horizon: 16
    obs_steps: 2
    action_steps: 8
    train_timesteps: 100
    inference_steps: 10
    scheduler: ddim
    beta_schedule: squaredcos_cap_v2
    beta_start: 1.0e-4
    beta_end: 0.02
    clip_sample: true
    prediction_type: sample
    down_dims: [512, 1024, 2048]
    step_embed_dim: 128
    kernel_size: 5
    groups: 8
    state_mlp: [64, 64]
    ema: true
    ema_power: 0.75
    ema_max_decay: 0.9999
optim:
  optimizer: adamw
  lr: 1.0e-4
  betas: [0.95, 0.999]
  weight_decay: 1.0e-6
  schedule: cosine
  warmup_steps: 500
  grad_clip: null
  batch_size: 128
  epochs: 3000
eval:
  every_epochs: 200
