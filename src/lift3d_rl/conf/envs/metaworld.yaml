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
# Text description of every MetaWorld v3 task (stage-1 frames: the task text CLIP reads to
# find the task-relevant patches). Imperative sentences naming the objects in the scene.
descriptions:
  assembly: pick up the green round nut and place it onto the red peg
  basketball: pick up the orange basketball and dunk it into the hoop
  bin-picking: pick up the green cube from the red bin and place it into the blue bin
  box-close: grasp the brown lid and place it on top of the box to close it
  button-press: press the red button on the yellow box from the front
  button-press-topdown: press the red button on the yellow box from the top
  button-press-topdown-wall: press the red button on the yellow box from the top, behind a wall
  button-press-wall: press the red button on the yellow box from the front, behind a wall
  coffee-button: push the button on the coffee machine
  coffee-pull: pull the brown mug away from the coffee machine
  coffee-push: push the brown mug under the coffee machine
  dial-turn: rotate the dial on the box by a quarter turn
  disassemble: pick the green round nut up and off the red peg
  door-close: push the black door closed
  door-lock: turn the lock on the black door down to lock it
  door-open: pull the handle to open the black door
  door-unlock: turn the lock on the black door up to unlock it
  drawer-close: push the green drawer closed
  drawer-open: pull the green drawer open by its handle
  faucet-close: rotate the red faucet handle clockwise to close the faucet
  faucet-open: rotate the red faucet handle counter-clockwise to open the faucet
  hammer: grasp the red hammer and hammer the nail into the wall
  hand-insert: move the brown block into the hole in the table
  handle-press: press the red handle down
  handle-press-side: press the red handle down from the side
  handle-pull: pull the red handle up
  handle-pull-side: pull the red handle up from the side
  lever-pull: pull the lever up
  peg-insert-side: pick up the green peg and insert it sideways into the hole in the red box
  peg-unplug-side: pull the green peg sideways out of the hole in the red box
  pick-out-of-hole: pick the green peg up out of the hole
  pick-place: pick up the red puck and place it at the goal
  pick-place-wall: pick up the red puck and place it at the goal behind a wall
  plate-slide: slide the black plate into the cabinet
  plate-slide-back: slide the black plate out of the cabinet
  plate-slide-back-side: slide the black plate sideways out of the cabinet
  plate-slide-side: slide the black plate sideways into the cabinet
  push: push the red puck to the goal
  push-back: push the brown block backwards to the goal
  push-wall: push the red puck around the wall to the goal
  reach: move the gripper to the red goal point
  reach-wall: move the gripper over the wall to the red goal point
  shelf-place: pick up the blue block and place it on the shelf
  soccer: push the soccer ball into the goal
  stick-pull: grasp the blue stick and use it to pull the thermos to the goal
  stick-push: grasp the blue stick and use it to push the thermos to the goal
  sweep: sweep the brown block off the side of the table
  sweep-into: sweep the brown block into the hole in the table
  window-close: push the window closed by its handle
  window-open: push the window open by its handle
