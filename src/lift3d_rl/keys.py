"""Every TensorDict key the library reads or writes, in one place.

Shapes are per environment step (no batch or time dimensions; those live in
``batch_size``). Demonstration datasets use exactly these keys, so a replay-buffer
sample and an env step feed the same policy unchanged.
"""

from __future__ import annotations

# --- written by the environment stack ------------------------------------------------
# (D,) float32  the simulator's full state vector (MetaWorld 39: end effector, gripper, object
# and goal positions; Adroit door 39, ...). PRIVILEGED: it holds what a point-cloud policy
# must infer from the cloud (object and goal positions), so it is kept for the scripted
# experts, replay checks and robot_state, under a name that no policy reads by accident
# (gymnasium/TorchRL call it "observation", the default in_key of many TorchRL modules;
# the stack renames it, so a module reading "observation" fails instead of cheating).
PRIVILEGED_STATE = "privileged_state"
# (S,) float32  MetaWorld: end-effector xyz (m, world) + gripper opening in [0, 1] (S = 4);
# Adroit: the arm + hand joint angles (door 27, hammer 26, pen 24, relocate 30)
ROBOT_STATE = "robot_state"
DEPTH = "depth"  # (H, W) float32  metric z-depth in metres along the optical axis
PIXELS = "pixels"  # (H, W, 3) uint8  RGB image (optional; video and 2D baselines)
POINT_CLOUD = "point_cloud"  # (N, 3) float32  metres, world frame, after crop + sampling
POINT_RGB = "point_rgb"  # (N, 3) float32  colour of each point in [0, 1] (optional)
NUM_VALID_POINTS = "num_valid_points"  # (1,) int64  points that survived the crop (before padding)
SUCCESS = "success"  # (1,) bool  the env's info["success"], also read as ("next", "success")
ACTION = "action"  # (A,) float32  in [-1, 1]: MetaWorld A = 4, Adroit 24-30 (the action_spec)
# ()  NonTensor str  the task's instruction (its description in the benchmark definition),
# at the root as in TorchRL's VLA schema (torchrl.data.vla.INSTRUCTION_KEY, LiberoWrapper);
# demo datasets store it once in metadata.json and load_split puts it back on every step
LANGUAGE_INSTRUCTION = "language_instruction"

# --- written by demonstration collection ---------------------------------------------
EPISODE = "episode"  # (1,) int64  episode index inside a dataset
STEP = "step_count"  # (1,) int64  TorchRL StepCounter's key
SEED = "seed"  # (1,) int64  layout seed of the episode (imported demos: source episode id)

# --- written by stage-1 frame datasets (lift3d_rl.data.frames.store) --------------------------
AFFORDANCE = "affordance"  # (H, W) bool  pixels of the task's objects and the gripper (sim)
TASK_INDEX = "task_index"  # (1,) int64  index into the dataset's task descriptions
FRAME_INDEX = "frame_index"  # (1,) int64  frame index inside its episode

# --- observation history and action chunks (diffusion policies, e.g. DP3) -------------
HISTORY_POINT_CLOUD = ("history", POINT_CLOUD)  # (T_o, N, 3)  the last T_o clouds, oldest first
HISTORY_ROBOT_STATE = ("history", ROBOT_STATE)  # (T_o, 4)  the last T_o robot states
ACTION_HORIZON = ("horizon", ACTION)  # (H, 4)  demonstrated actions of a training window
ACTION_CHUNK = "action_chunk"  # (T_a, 4)  predicted actions, executed one per env step
IS_INIT = "is_init"  # (1,) bool  TorchRL InitTracker: true on the first step of an episode

# --- model intermediates: namespaced, dropped from rollouts ---------------------------
TOKENS = ("policy", "tokens")  # (T, D)
CENTERS = ("policy", "centers")  # (T, 3)
# (L,) int16/int32  the tokenizer's FPS centres + kNN groups of this cloud, cached for training
# (lift3d_rl.models.token_cache; L = PointTokenizer.index_size(N)); never an env output
TOKEN_INDEX = ("policy", "token_index")
EMBEDDING = ("policy", "embedding")  # (D,)
CONDITION = ("policy", "condition")  # (C,)  the instruction's task-id or text embedding
CONDITION_TOKEN = ("policy", "condition_token")  # (1, D)  the condition as one ViT token
AFFORDANCE_SCORES = ("mae", "affordance_scores")  # (N_patches,) float  patch affordance, [0, 1]

# root keys left to TorchRL: "reward", "done", "terminated", "truncated", "next",
# "step_count", "episode_reward", "is_init".
