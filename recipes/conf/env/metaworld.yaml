# The paper's MetaWorld env settings (EnvConfig fields), the same values as the benchmark
# definition envs/metaworld.yaml (`env:` there); tests/test_config.py keeps them in sync.
# Recipes select it with `defaults: [bc_schema, env: metaworld, _self_]`.
suite: metaworld
task: button-press
camera: corner
image_size: 224
num_points: 1024
max_episode_steps: 200
crop_low: [-0.6, 0.25, 0.005]
crop_high: [0.6, 1.0, 0.9]
robot_state_indices: [0, 1, 2, 3]
