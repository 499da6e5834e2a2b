"""Hydra launcher plugins for sweeps: which pip extra each needs, checked before a sweep.

The package ships launcher configs (``recipes/conf/hydra/launcher/{joblib,submitit_local,
submitit_slurm}.yaml``) for hydra's own launcher plugins. Each config registers
:func:`require_launcher_plugin` as a hydra callback, so a sweep whose plugin is not
installed stops before any job starts, with the ``pip install`` line that fixes it
(instead of hydra's ``Unknown plugin class``).

Examples:
    >>> LAUNCHER_PLUGINS["joblib"].package
    'hydra-joblib-launcher'
    >>> missing_launcher_plugin("hydra_plugins.hydra_submitit_launcher.submitit_launcher."
    ...                         "SlurmLauncher") in (None, LAUNCHER_PLUGINS["submitit_slurm"])
    True
"""

from __future__ import annotations

import importlib.util
import warnings
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class LauncherPlugin:
    """One hydra launcher plugin: its python module, pip package and our extra."""

    module: str  # e.g. "hydra_plugins.hydra_joblib_launcher"
    package: str  # pip name
    extra: str  # lift3d_rl extra that installs it

    def install_hint(self) -> str:
        return f"pip install 'lift3d_rl[{self.extra}]' (or: pip install {self.package})"


_JOBLIB = LauncherPlugin("hydra_plugins.hydra_joblib_launcher", "hydra-joblib-launcher", "joblib")
_SUBMITIT = LauncherPlugin("hydra_plugins.hydra_submitit_launcher", "hydra-submitit-launcher",
                           "submitit")
LAUNCHER_PLUGINS: dict[str, LauncherPlugin] = {
    "joblib": _JOBLIB, "submitit_local": _SUBMITIT, "submitit_slurm": _SUBMITIT,
}


def missing_launcher_plugin(target: str) -> LauncherPlugin | None:
    """The plugin a launcher ``_target_`` needs if it is not importable, else ``None``."""
    for plugin in LAUNCHER_PLUGINS.values():
        if target.startswith(plugin.module + "."):
            try:
                found = importlib.util.find_spec(plugin.module) is not None
            except ModuleNotFoundError:  # the hydra_plugins namespace itself is absent
                found = False
            return None if found else plugin
    return None


class LauncherPluginMissing(SystemExit):
    """A sweep selected a launcher whose hydra plugin is not installed.

    A ``SystemExit`` because hydra turns exceptions raised in callbacks into warnings;
    this one must stop the sweep before any job starts.
    """


def check_launcher_config(launcher_cfg: Any) -> None:
    """Raise :class:`LauncherPluginMissing` naming the extra if the plugin is absent.

    Args:
        launcher_cfg: ``cfg.hydra.launcher`` (anything with a ``_target_``).
    """
    target = str(launcher_cfg.get("_target_", "")) if hasattr(launcher_cfg, "get") else ""
    plugin = missing_launcher_plugin(target)
    if plugin is not None:
        raise LauncherPluginMissing(
            f"the selected hydra launcher ({target}) needs the {plugin.package} plugin, "
            f"which is not installed: {plugin.install_hint()}; or drop hydra/launcher= to "
            "run the jobs one after another"
        )


def quiet_schema_matching_warning() -> None:
    """Silence hydra's "validated against ConfigStore schema" note for our launcher configs.

    Our ``hydra/launcher/<name>.yaml`` files share their names with the plugins' schemas
    on purpose (``hydra/launcher=joblib``), so hydra validates them against the schema and
    warns that this matching is deprecated; the files are complete on their own, so they
    keep working when hydra drops the matching.
    """
    warnings.filterwarnings("ignore", message=r"(?s).*is validated against ConfigStore schema")


def require_launcher_plugin() -> Any:
    """A hydra ``Callback`` that checks the launcher plugin when a multirun starts.

    Used as ``hydra.callbacks.require_launcher_plugin._target_`` by the shipped launcher
    configs (hydra is imported here, lazily, not at module level).
    """
    from hydra.experimental.callback import Callback

    class RequireLauncherPlugin(Callback):
        def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
            check_launcher_config(config.hydra.launcher)

        def __setstate__(self, state: dict[str, Any]) -> None:
            # unpickled in each sweep job process before hydra composes the job's config
            quiet_schema_matching_warning()
            self.__dict__.update(state)

    return RequireLauncherPlugin()
