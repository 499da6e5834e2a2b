# Recorded Adroit expert demos (Minari D4RL/{task}/expert-v2), replayed and rendered in
# our env (see lift3d_rl.data.demos.minari):
#   minari download D4RL/door/expert-v2            # once, or data.download=true
#   python recipes/import_adroit.py task=door       # shorthands: task, camera, episodes
#   python recipes/import_adroit.py 'tasks=[hammer,door,pen]' data.download=true
# Paper defaults: 100 train (+ 5 val) episodes of 100 steps per task.
defaults:
  - collect_schema
  - env: adroit
  - override hydra/job_logging: stdout  # no log file in the launch directory
  - _self_

task: door
camera: vil_camera
episodes: 100
seed: 0                     # unused by imports (the dataset fixes the episodes)

env:
  task: ${task}
  camera: ${camera}

data:
  root: data/demos          # relative to the launch directory; Adroit goes to <root>/adroit/
  train_episodes: ${episodes}
  val_episodes: 5
  train_seed_start: ${seed}
  min_success_steps: 5
  max_retries: 50
  source: null              # null: D4RL/{task}/expert-v2
  episode_steps: null       # null: 100 (envs/adroit.yaml demos.steps)
  download: false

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
    dir: outputs/import/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
