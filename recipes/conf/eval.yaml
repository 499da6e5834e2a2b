# Evaluate a checkpoint: python recipes/eval_metaworld.py checkpoint=<path/to/best.pt or run dir>
# env.<field>=... (any EnvConfig field, e.g. env.camera=corner2 env.task=reach) evaluates on
# another env; unset fields keep the checkpoint's values.
defaults:
  - eval_schema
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

hydra:
  job:
    chdir: false
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
