# One SLURM array task per sweep job (hydra-submitit-launcher: pip install
# 'lift3d_rl[submitit]'). Override the site-specific keys on the command line:
#   python recipes/bc_metaworld.py --config-name sweep_baselines -m \
#       hydra/launcher=submitit_slurm hydra.launcher.partition=gpu hydra.launcher.account=me
# Defaults size one paper-protocol run (Lift3D ViT-B/32, 100 epochs, 10 x 25-rollout
# evaluations): 1 GPU, 16 CPUs (evaluation env workers), 2 h. A job that hits the time
# limit is requeued up to max_num_timeout times and continues from checkpoints/last.pt
# (the sweep presets set resume=auto); add checkpoint_every_steps=N to lose less.
# The keys are those of the plugin's SlurmQueueConf; this file replaces its defaults.
defaults:
  - /hydra/callbacks: require_launcher_plugin
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 120          # per job, minutes
cpus_per_task: 16
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 64
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null           # your cluster's GPU partition, e.g. hydra.launcher.partition=gpu
qos: null
comment: null
constraint: null          # e.g. h100
exclude: null
gres: null                # some sites want gres=gpu:1 instead of gpus_per_node
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120       # USR1 this long before the limit: submitit requeues the job
max_num_timeout: 3        # requeues on timeout/preemption (safe: runs resume from last.pt)
additional_parameters: {}
array_parallelism: 256    # array tasks running at once
setup: null               # shell lines before srun, e.g. ["module load cuda"]
