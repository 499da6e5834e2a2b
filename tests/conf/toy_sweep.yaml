# The sweep tests' preset: recipes/conf/sweep_quick.yaml (restartable sweep layout) sized
# for the toy env of tests/test_training_toys.py; 2 jobs (two cameras).
defaults:
  - sweep_quick
  - _self_

env:
  num_points: 8
  max_episode_steps: 20
data:
  train_episodes: 3
  val_episodes: 1
policy:
  head:
    hidden: [16]
optim:
  epochs: 2
  batch_size: 8
  warmup_fraction: 0.0
eval:
  every_epochs: 1
  episodes: 2
  num_envs: 1
  videos: 0
  # a fresh env per evaluation: the kill hook of tests/toy_sweep_app.py counts env builds
  # to die at the second evaluation (kept workers build the env once per run)
  persistent_workers: false
logger:
  backend: none
  exp_name: toy_sweep

hydra:
  searchpath:
    - file://${oc.env:LIFT3D_RECIPES_CONF}
  sweeper:
    params:
      +method: lift3d_tiny
      env.camera: corner,corner2
