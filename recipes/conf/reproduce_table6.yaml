# Reproduction check against the paper's Table 6 (MetaWorld): the weight-free baselines as
# the paper ran them (PointNet, PointNet++, DP3; recipes/conf/method/*.yaml) under the
# paper's protocol (protocol/paper.yaml: 100 epochs, 25 rollouts every 10 epochs, best and
# last kept; DP3 keeps its own 3000-epoch schedule), both cameras, one seed.
#   python recipes/bc_metaworld.py --config-name reproduce_table6 -m                # all 15 tasks
#   python recipes/bc_metaworld.py --config-name reproduce_table6 -m env.task=reach,handle-pull
#   python recipes/bc_metaworld.py --config-name reproduce_table6 -m protocol=official
#   python recipes/summarize.py runs/reproduce_table6 --out results/table6
# The summarizer prints our best success per task and group next to the paper's Table 6
# number (shipped in envs/metaworld.yaml: paper) and the number of evaluations behind
# "best". DP3 (a 255 M-parameter U-Net, batch 128) needs a GPU: add device=cuda.
# Restartable (sweep/restartable.yaml): re-running the command skips finished jobs and
# resumes interrupted ones.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: reproduce_table6

hydra:
  sweeper:
    params:
      +method: pointnet,pointnet2,dp3
      env.task: button-press,drawer-open,reach,handle-pull,peg-unplug-side,lever-pull,dial-turn,hammer,sweep-into,bin-picking,push-wall,box-close,assembly,hand-insert,shelf-place
      env.camera: corner,corner2
      seed: 0
