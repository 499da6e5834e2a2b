# Parallel sweep jobs on one machine (hydra-joblib-launcher: pip install 'lift3d_rl[joblib]').
#   python recipes/bc_metaworld.py --config-name sweep_quick -m hydra/launcher=joblib \
#       hydra.launcher.n_jobs=4 torch_threads=1 eval.torch_threads=1
# Each job is a separate process (loky); give each n_cores / n_jobs torch threads.
# The keys are those of the plugin's JobLibLauncherConf; this file replaces its defaults.
defaults:
  - /hydra/callbacks: require_launcher_plugin
  - _self_

_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2                 # jobs at a time (-1: one per CPU core)
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
