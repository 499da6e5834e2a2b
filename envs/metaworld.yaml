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

# The paper's MetaWorld results: Table 6 (appendix) per task and Table 4 per group, success
# rate in percent, each the best of the training-time evaluations, averaged over the corner
# and corner2 cameras. `method` is our method preset for the row
# (recipes/conf/method/<method>.yaml; null: no preset); recipes/summarize.py prints these
# next to our numbers. tests/test_env_benchmark.py checks that the group means of the
# per-task numbers give Table 4.
paper:
  source: "Lift3D (CVPR 2025), Table 6 (per task) and Table 4 (group means)"
  rows:
    "CLIP":
      method: clip
      groups: {easy: 72.9, medium: 68.8, hard: 50.0, very_hard: 26.0, mean: 65.3}
      success:
        {button-press: 100, drawer-open: 100, reach: 56, handle-pull: 22, peg-unplug-side: 78,
         lever-pull: 72, dial-turn: 82, hammer: 88, sweep-into: 40, bin-picking: 92,
         push-wall: 64, box-close: 60, assembly: 64, hand-insert: 36, shelf-place: 26}
    "R3M":
      method: r3m
      groups: {easy: 84.6, medium: 66.4, hard: 83.0, very_hard: 36.0, mean: 75.1}
      success:
        {button-press: 92, drawer-open: 100, reach: 60, handle-pull: 68, peg-unplug-side: 96,
         lever-pull: 76, dial-turn: 100, hammer: 60, sweep-into: 60, bin-picking: 60,
         push-wall: 60, box-close: 92, assembly: 100, hand-insert: 66, shelf-place: 36}
    "VC-1":
      method: vc1
      groups: {easy: 62.6, medium: 71.6, hard: 52.0, very_hard: 12.0, mean: 60.8}
      success:
        {button-press: 96, drawer-open: 100, reach: 30, handle-pull: 10, peg-unplug-side: 50,
         lever-pull: 76, dial-turn: 76, hammer: 88, sweep-into: 60, bin-picking: 80,
         push-wall: 64, box-close: 66, assembly: 60, hand-insert: 44, shelf-place: 12}
    "PointNet":
      method: pointnet
      groups: {easy: 72.0, medium: 37.6, hard: 66.0, very_hard: 14.0, mean: 55.9}
      success:
        {button-press: 100, drawer-open: 100, reach: 52, handle-pull: 4, peg-unplug-side: 68,
         lever-pull: 86, dial-turn: 94, hammer: 38, sweep-into: 24, bin-picking: 44,
         push-wall: 36, box-close: 46, assembly: 100, hand-insert: 32, shelf-place: 14}
    "PointNet++":
      method: pointnet2
      groups: {easy: 70.3, medium: 59.6, hard: 61.0, very_hard: 12.0, mean: 61.6}
      success:
        {button-press: 98, drawer-open: 84, reach: 48, handle-pull: 12, peg-unplug-side: 78,
         lever-pull: 94, dial-turn: 78, hammer: 70, sweep-into: 42, bin-picking: 72,
         push-wall: 28, box-close: 86, assembly: 96, hand-insert: 26, shelf-place: 12}
    "PointNeXt":
      method: null
      groups: {easy: 82.6, medium: 62.8, hard: 59.0, very_hard: 20.0, mean: 68.7}
      success:
        {button-press: 100, drawer-open: 100, reach: 36, handle-pull: 78, peg-unplug-side: 92,
         lever-pull: 80, dial-turn: 92, hammer: 50, sweep-into: 78, bin-picking: 82,
         push-wall: 26, box-close: 78, assembly: 98, hand-insert: 20, shelf-place: 20}
    "SPA":
      method: null
      groups: {easy: 72.6, medium: 77.4, hard: 66.0, very_hard: 16.0, mean: 69.5}
      success:
        {button-press: 100, drawer-open: 96, reach: 56, handle-pull: 36, peg-unplug-side: 68,
         lever-pull: 68, dial-turn: 84, hammer: 100, sweep-into: 64, bin-picking: 92,
         push-wall: 55, box-close: 76, assembly: 96, hand-insert: 36, shelf-place: 16}
    "DP3":
      method: dp3
      groups: {easy: 85.7, medium: 49.6, hard: 57.0, very_hard: 18.0, mean: 65.3}
      success:
        {button-press: 100, drawer-open: 100, reach: 40, handle-pull: 90, peg-unplug-side: 98,
         lever-pull: 80, dial-turn: 92, hammer: 100, sweep-into: 22, bin-picking: 24,
         push-wall: 54, box-close: 48, assembly: 100, hand-insert: 14, shelf-place: 18}
    "Lift3D (DINOv2)":
      method: lift3d_dinov2
      groups: {easy: 93.1, medium: 82.4, hard: 88.0, very_hard: 28.0, mean: 84.5}
      success:
        {button-press: 100, drawer-open: 100, reach: 80, handle-pull: 100, peg-unplug-side: 96,
         lever-pull: 76, dial-turn: 100, hammer: 100, sweep-into: 80, bin-picking: 100,
         push-wall: 40, box-close: 92, assembly: 100, hand-insert: 76, shelf-place: 28}
    "Lift3D (CLIP)":
      method: lift3d_clip
      groups: {easy: 94.0, medium: 78.8, hard: 82.0, very_hard: 42.0, mean: 83.9}
      success:
        {button-press: 100, drawer-open: 100, reach: 74, handle-pull: 100, peg-unplug-side: 98,
         lever-pull: 86, dial-turn: 100, hammer: 94, sweep-into: 72, bin-picking: 92,
         push-wall: 44, box-close: 92, assembly: 100, hand-insert: 64, shelf-place: 42}
# Scene facts for perturbed evaluation (lift3d_rl.envs.perturb): the bodies whose geoms are
# the table and the background (the appearance factor recolours them), and the table-top
# region (x, y bounds in metres, top at z) that distractors and widened layouts stay in
# (the table is x +-0.7, y 0.2-1.0, inside retaining walls at x +-0.69, y 0.21 and 0.99);
# distractors stand on level static plates up to max_raise above the top (pick-out-of-hole's
# plate, hand-insert's table are 5 cm higher), never in a hole. A body missing from a task's
# scene is skipped (hand-insert and sweep-into have no retaining wall).
perturb:
  table_bodies: [tablelink]
  background_bodies: [world, RetainingWall]
  table_top: {low: [-0.6, 0.3], high: [0.6, 0.95], z: 0.0, max_raise: 0.06}
# Entries in the world frame (training-time rigid augmentation moves them with the cloud):
# start indices of xyz triples in the raw observation (the end effector) and in the action
# (the end effector's xyz motion).
world_frame: {observation_positions: [0], action_deltas: [0]}
