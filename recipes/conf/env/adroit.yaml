# The paper's Adroit env settings (EnvConfig fields), the same values as the benchmark
# definition envs/adroit.yaml (`env:` there); tests/test_config.py keeps them in sync.
# The horizon, crop box and robot state are per task (envs/adroit.yaml `task_env`), so
# they stay null here and follow env.task. Select it with `env=adroit` or
# `defaults: [bc_schema, env: adroit, _self_]`.
suite: adroit
task: door
camera: vil_camera
image_size: 224
num_points: 1024
