# Scripted-expert demonstrations for MetaWorld (see lift3d_rl.data).
#   python recipes/collect_metaworld.py task=button-press camera=corner episodes=25 seed=0
#   (shorthands for env.task, env.camera, data.train_episodes, data.train_seed_start)
#   python recipes/collect_metaworld.py tasks=[button-press,drawer-open] cameras=[corner,corner2]
#   python recipes/collect_metaworld.py -m env.task=assembly,hammer     # hydra sweep
# Paper defaults: 25 train + 5 val episodes of 200 steps, kept if successful on >= 5 steps.
defaults:
  - collect_schema
  - override hydra/job_logging: stdout  # no log file in the launch directory
  - _self_

task: button-press
camera: corner
episodes: 25
seed: 0

env:
  task: ${task}
  camera: ${camera}
  num_points: 1024
  image_size: 224
  max_episode_steps: 200

data:
  root: data/demos          # relative to the launch directory
  train_episodes: ${episodes}
  val_episodes: 5
  train_seed_start: ${seed}
  val_seed_start: 10000
  min_success_steps: 5
  max_retries: 50
  store_depth: false
  store_pixels: false

tasks: []                   # empty: env.task
cameras: []                 # empty: env.camera
overwrite: false
progress: true

hydra:  # writes nothing of its own: outputs go where the command's options say
  output_subdir: null
  job:
    chdir: false
  run:
    dir: .
  sweep:
    dir: outputs/collect/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
