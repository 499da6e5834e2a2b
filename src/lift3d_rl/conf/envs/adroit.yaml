# Adroit hand tasks (gymnasium-robotics 1.4.2, ids AdroitHand<Task>-v1, mujoco 3.3.0) as
# point-cloud envs built by `lift3d_rl.envs.make_adroit_env`. Same schema as metaworld.yaml
# (name, suite, groups, cameras, env, demo fields) plus per-task `crop_boxes`.
# Load it with `lift3d_rl.envs.load_benchmark("adroit")`.
name: adroit
suite: gymnasium-robotics-adroit-v1
groups:
  all: [door, hammer, pen, relocate]
cameras: [vil_camera, fixed]  # pen also has view_1 ... view_5; there is no `top` camera
env:
  camera: vil_camera
  image_size: 128
  num_points: 512
  max_episode_steps: 200
# World-frame crop boxes in metres (table top at z = 0, table |x|, |y| <= 0.45, floor at
# z = -1). z >= 0.005 drops the table top and the floor; y >= -0.45 (the table's near edge)
# drops most of the forearm, which hangs off the table towards the camera. The x/y/z
# extents keep the task object and its goal (door frame/handle, hammer + nail board, pen +
# target pen, ball + translucent 7 cm target sphere) and the hand over its working range;
# measured over 6 seeds x 60 random-action steps, extreme random poses of door and
# relocate (free arm) can still push the wrist/fingers past the box (|x| up to 0.7 m,
# z up to 0.76 m); those parts are then cropped.
# Points left in the box (before FPS) at reset and after 5-10 random-action steps,
# seeds 0-3, vil_camera / fixed (ranges rounded):
#   84x84:   door 1250-1400 / 1900-2500  hammer 185-210 / 800-930
#            pen 140-155 / 680-730       relocate 165-245 / 730-1140
#   128x128: door 2900-3300 / 4500-5700  hammer 400-480 / 1850-2070
#            pen 325-365 / 1550-1700     relocate 370-570 / 1690-2650
#   224x224: door 9050-9950 / 13750-17500  hammer 1300-1520 / 5660-6420
#            pen 1010-1110 / 4770-5250     relocate 1190-1740 / 5190-8120
# So with the defaults (vil_camera, 128x128, 512 points) hammer, pen and relocate have
# fewer than 512 points and are padded by repeating real points (see num_valid_points);
# use camera=fixed or image_size=224 to get 512 distinct points.
crop_boxes:
  door:
    low: [-0.5, -0.45, 0.005]
    high: [0.5, 0.45, 0.75]
  hammer:
    low: [-0.4, -0.45, 0.005]
    high: [0.4, 0.25, 0.6]
  pen:
    low: [-0.35, -0.45, 0.005]
    high: [0.35, 0.1, 0.5]
  relocate:
    low: [-0.5, -0.45, 0.005]
    high: [0.5, 0.45, 0.8]
demos_per_task: null  # no expert policy ships offline; demos need an external policy
demo_steps: 200
