# Evaluate a checkpoint: python recipes/eval_metaworld.py checkpoint=<path/to/best.pt or run dir>
# env.<field>=... (any EnvConfig field, e.g. env.camera=corner2 env.task=reach) evaluates on
# another env; unset fields keep the checkpoint's values.
defaults:
  - eval_schema
  - override hydra/job_logging: stdout  # no log file in the launch directory
  - _self_

checkpoint: ???
eval:
  episodes: 25
  seed_start: 100000
  num_envs: 1
  parallel: false
  stop_on_success: true
  videos: 0
  mode: collector

hydra:  # writes nothing of its own: outputs go where the command's options say
  output_subdir: null
  job:
    chdir: false
  run:
    dir: .
