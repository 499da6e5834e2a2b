# @package hydra.callbacks.require_launcher_plugin
# Stops a sweep before any job starts when the selected launcher's plugin is missing,
# naming the pip extra (used by the launcher configs in ../launcher/).
_target_: lift3d_rl.launchers.require_launcher_plugin
