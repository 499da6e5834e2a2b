# @package _global_
# Restartable sweeps: every job has a fixed directory, and re-launching the same command
# (after a crash, a kill, a SLURM time limit) skips finished jobs, resumes interrupted
# ones from checkpoints/last.pt and starts the rest; no job is run twice, none is lost.
#   runs/<exp_name>/<override_dirname>, e.g. runs/sweep_quick/+method=pointnet,env.camera=corner,...
# Keys that do not change what a run computes (where it runs, how fast, how visibly) are
# left out of the directory name, so a re-launch may change them: they are exactly the
# keys a resumed run may change (lift3d_rl.training.resume_checks.RESUMABLE_KEYS; a test
# keeps the two lists equal). Choose another sweep with hydra.sweep.dir=<dir> or
# logger.exp_name=<name>; summarise with python recipes/summarize.py runs/<exp_name>.
resume: auto

hydra:
  sweep:
    dir: runs/${logger.exp_name}
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys:
          - optim.max_steps
          - logger.backend
          - logger.project
          - logger.exp_name
          - device
          - run_dir
          - resume
          - overwrite
          - checkpoint_every_steps
          - torch_threads
          - compile
          - env.device
          - data.root
          - data.collect_if_missing
          - eval.every_epochs
          - eval.episodes
          - eval.seed_start
          - eval.num_envs
          - eval.parallel
          - eval.stop_on_success
          - eval.videos
          - eval.mode
          - eval.torch_threads
          - eval.persistent_workers
          - eval.perturb.camera.azimuth
          - eval.perturb.camera.distance
          - eval.perturb.camera.elevation
          - eval.perturb.camera.pose
          - eval.perturb.distractors.clearance
          - eval.perturb.distractors.count
          - eval.perturb.distractors.size
          - eval.perturb.layout.factor
          - eval.perturb.lighting.background
          - eval.perturb.lighting.color
          - eval.perturb.lighting.direction
          - eval.perturb.lighting.intensity
          - eval.perturb.lighting.table
          - eval.perturb.noise.edge_dropout
          - eval.perturb.noise.edge_threshold
          - eval.perturb.noise.holes
          - eval.perturb.noise.preset
          - eval.perturb.noise.quantization
          - eval.perturb.noise.sigma
          - eval.perturb.noise.sigma_per_m2
          - eval.perturb.seed
