# The SLURM code path on one machine (hydra-submitit-launcher: pip install
# 'lift3d_rl[submitit]'): every job is a submitit subprocess with its own log under
# <sweep dir>/.submitit/<job id>/, all jobs of the sweep at once.
#   python recipes/bc_metaworld.py --config-name sweep_quick -m hydra/launcher=submitit_local
# The keys are those of the plugin's LocalQueueConf; this file replaces its defaults.
defaults:
  - /hydra/callbacks: require_launcher_plugin
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 120          # a job still running then is killed (resume=auto picks it up)
cpus_per_task: null
gpus_per_node: null       # 1: the job sees one GPU (CUDA_VISIBLE_DEVICES)
tasks_per_node: 1
mem_gb: null
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
