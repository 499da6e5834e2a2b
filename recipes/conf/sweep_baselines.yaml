# The paper's Table 4 (MetaWorld): every method x 15 tasks x 2 cameras x 3 seeds.
#   python recipes/bc_metaworld.py --config-name sweep_baselines -m
#   python recipes/summarize.py runs/sweep_baselines --tasks metaworld --out results/baselines
# Narrow it on the command line (a command-line value replaces the sweep's list), e.g.
#   ... -m +method=pointnet,pointnet2 env.task=button-press,drawer-open seed=0
# Paper-table reproduction of the weight-free baselines with the paper's numbers beside
# ours: --config-name reproduce_table6 (docs/comparing-runs.md).
# Pretrained weights download on first use (docs/models.md "Use pretrained weights"); run one job
# first, or set HF_HUB_OFFLINE=1 after filling the cache. Methods: recipes/conf/method/*.yaml.
defaults:
  - paper
  - sweep: restartable
  - _self_

logger:
  exp_name: sweep_baselines

hydra:
  sweeper:
    params:
      +method: lift3d_clip,lift3d_dinov2,clip,r3m,vc1,pointnet,pointnet2,dp3
      env.task: button-press,drawer-open,reach,handle-pull,peg-unplug-side,lever-pull,dial-turn,hammer,sweep-into,bin-picking,push-wall,box-close,assembly,hand-insert,shelf-place
      env.camera: corner,corner2
      seed: 0,1,2
