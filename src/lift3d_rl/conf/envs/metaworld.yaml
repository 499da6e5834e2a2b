# MetaWorld benchmark of Lift3D (CVPR 2025, Sec. 4.1 and Table 1): 15 tasks in four
# difficulty groups, two corner cameras (scores are averaged over both), 224x224 depth,
# 1024-point single-view clouds, 200-step episodes, 25 demos of 200 steps per task.
# Canonical copy (shipped as package data): src/lift3d_rl/conf/envs/metaworld.yaml;
# envs/metaworld.yaml at the repository root is a symlink to it.
# Load it with `lift3d_rl.envs.load_benchmark("metaworld")`; `env` holds EnvConfig fields
# (the defaults of every task: EnvConfig fields left null take these values).
# Built by lift3d_rl.envs.metaworld.MetaWorldSuite (registry: lift3d_rl.envs.SUITES).
name: metaworld
title: MetaWorld
package: metaworld 3.x, v3 goal-observable tasks  # task names below drop the -v3 suffix
groups:
  easy: [button-press, drawer-open, reach, handle-pull, peg-unplug-side, lever-pull, dial-turn]
  medium: [hammer, sweep-into, bin-picking, push-wall, box-close]
  hard: [assembly, hand-insert]
  very_hard: [shelf-place]
cameras: [corner, corner2]
env:
  camera: corner
  image_size: 224
  num_points: 1024
  max_episode_steps: 200
  # World-frame workspace box in metres: the table top (z = 0), floor and walls fall
  # outside; the objects, the arm above the table and the goal markers stay inside.
  crop_low: [-0.6, 0.25, 0.005]
  crop_high: [0.6, 1.0, 0.9]
  robot_state_indices: [0, 1, 2, 3]  # observation[:4]: end-effector xyz + gripper opening
# The results tables show the difficulty-group means (Table 4) and every task (Table 6).
table: groups
demos:
  source: scripted  # metaworld.policies, rolled out through the env stack
  episodes: 25
  steps: 200
