"""Evaluate a saved checkpoint (``recipes/eval_metaworld.py``), on its own env or another.

The policy is rebuilt from the checkpoint's config and its weights restored; nothing is
downloaded (``policy.encoder.pretrained`` and ``policy.encoder.checkpoint`` are switched
off: the checkpoint holds every weight). ``env.*`` overrides (:class:`EnvOverrides`) move
the evaluation to another task or camera (or crop box, horizon, ...) as long as the
policy still gets the observation shapes it was trained on; a change that alters them
(``num_points``, ``image_size`` for image encoders, the robot-state or action size) is
refused, naming the field, the checkpoint's value and the requested one.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from datetime import datetime
from pathlib import Path
from typing import Any

from lift3d_rl import keys
from lift3d_rl.checks import ConfigError
from lift3d_rl.config import EnvConfig, EvalConfig, EvalRunConfig
from lift3d_rl.disk import MB, check_free_space
from lift3d_rl.envs.checks import env_problems
from lift3d_rl.envs.instructions import task_instructions
from lift3d_rl.envs.perturb import active_factors, perturbed_factory
from lift3d_rl.envs.registry import RESOLVED_FIELDS
from lift3d_rl.envs.suite import get_suite, make_env, resolve_env_config
from lift3d_rl.envs.task_list import settle_task_list, task_configs, task_label
from lift3d_rl.models.conditioning import UnknownInstructionError, check_instructions
from lift3d_rl.runs.checkpoint import load_checkpoint, load_model_state, stage1_problem
from lift3d_rl.runs.config import bc_config_from_dict, without_weight_sources
from lift3d_rl.runs.policy import EnvFactory, make_policy_default
from lift3d_rl.runs.rundir import checkpoint_file, write_json_atomic
from lift3d_rl.training.checks import check_eval_config, eval_seed_overlap
from lift3d_rl.training.eval_output import output_problems, output_target, unused_path
from lift3d_rl.training.evaluate import default_env_factory, eval_seeds, evaluate
from lift3d_rl.training.run import PolicyFactory
from lift3d_rl.training.video import record_videos
from lift3d_rl.weights import CheckpointMismatchError

__all__ = [
    "IncompatibleEnvError",
    "evaluate_checkpoint",
    "evaluation_env",
]


class IncompatibleEnvError(ValueError):
    """An ``env.*`` override changes an observation or action shape the policy was built for."""




def _where(cfg: EnvConfig) -> dict[str, Any]:
    return {"suite": cfg.suite, "task": cfg.task, "camera": cfg.camera}


def _describe(cfg: EnvConfig) -> str:
    return f"{cfg.suite}/{task_label(cfg)} (camera {cfg.camera})"


def evaluation_env(trained: EnvConfig, overrides: Any) -> tuple[EnvConfig, dict[str, Any]]:
    """The env to evaluate on: the checkpoint's env with the non-``None`` overrides applied.

    On a change of task (or suite), the task-dependent fields the checkpoint left at its
    task's defaults (horizon, crop box, robot-state indices; the camera on a change of
    suite) take the new task's defaults; values the run had set itself are kept.

    Args:
        trained: the checkpoint's (resolved) env config.
        overrides: an :class:`EnvOverrides` (or any dataclass with its fields).

    Returns:
        The env config (validate, then resolve it: the re-defaulted fields are ``None``)
        and the overrides that changed a value, ``{field: value}``.
    """
    given = {k: v for k, v in dataclasses.asdict(overrides).items() if v is not None}
    changed = {k: v for k, v in given.items() if getattr(trained, k) != v}
    cfg = dataclasses.replace(trained, **given)
    if "task" in changed or "suite" in changed:
        old = _shared_defaults(trained)
        reset: dict[str, Any] = {
            f: None for f in RESOLVED_FIELDS if f not in given and f in old
            and getattr(trained, f) == old[f] and (f != "camera" or "suite" in changed)}
        # a plain EnvConfig again (not a ResolvedEnvConfig): the reset fields are unset
        cfg = EnvConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(EnvConfig)}
                        | reset)
    return cfg, changed


def _shared_defaults(trained: EnvConfig) -> dict[str, Any]:
    """The suite defaults of the checkpoint's task, or those all its tasks share (a list)."""
    try:
        suite = get_suite(trained.suite)
        per_task = [suite.task_defaults(t) for t in trained.tasks]
    except (ValueError, TypeError):
        return {}
    return {k: v for k, v in per_task[0].items() if all(d.get(k) == v for d in per_task)}


# observation key -> the EnvConfig fields that set its shape (named in the error)
_SHAPE_FIELDS: dict[Any, tuple[str, ...]] = {
    keys.POINT_CLOUD: ("num_points",),
    keys.POINT_RGB: ("num_points", "point_rgb"),
    keys.PIXELS: ("image_size", "render_rgb"),
    keys.DEPTH: ("image_size", "keep_depth"),
    keys.ROBOT_STATE: ("suite", "task", "robot_state_indices"),
    keys.ACTION: ("suite", "task"),
}


def _leaf(key: Any) -> Any:
    """Observation-history keys (``("history", k)``, DP3) stand for the env's ``k``."""
    return key[-1] if isinstance(key, tuple) and len(key) == 2 and key[0] == "history" else key


def _shapes(cfg: EnvConfig, env_factory: EnvFactory | None) -> dict[Any, tuple[int, ...]]:
    if len(cfg.tasks) > 1:  # the tasks share one observation layout (policy_env checks it)
        cfg = task_configs(cfg)[0]
    env = (env_factory or make_env)(cfg)
    try:
        spec = env.observation_spec
        out = {k: tuple(int(s) for s in spec[k].shape)
               for k in spec.keys(include_nested=True, leaves_only=True)}
        out[keys.ACTION] = tuple(int(s) for s in env.action_spec.shape)
        return out
    finally:
        env.close()


def check_compatible(policy: Any, trained: EnvConfig, target: EnvConfig,
                     env_factory: EnvFactory | None = None) -> None:
    """Refuse an evaluation env whose observations the policy cannot read as trained.

    Compares, for every key the policy reads (and the action), the shape the checkpoint's
    env gives with the one the evaluation env gives.

    Raises:
        IncompatibleEnvError: names the key, both shapes, and the ``env.*`` field(s) whose
            checkpoint and requested values differ.
    """
    if target == trained:
        return
    read = {_leaf(k) for k in getattr(policy, "in_keys", [])} | {keys.ACTION}
    old, new = _shapes(trained, env_factory), _shapes(target, env_factory)
    problems = []
    for key in sorted((k for k in read if k in old), key=str):
        if new.get(key) == old[key]:
            continue
        fields = [f for f in _SHAPE_FIELDS.get(key, ())
                  if getattr(trained, f) != getattr(target, f)]
        what = "; ".join(f"env.{f}={getattr(target, f)!r} (the checkpoint's: "
                         f"{getattr(trained, f)!r})" for f in fields) or "the env overrides"
        got = "no such key" if key not in new else f"shape {new[key]}"
        name = "action" if key == keys.ACTION else f"{key!r} observation"
        problems.append(f"{what}: the policy was trained on a {name} of shape {old[key]}, "
                        f"this env gives {got}")
    if problems:
        raise IncompatibleEnvError(
            "cannot evaluate this checkpoint on the requested env:\n  " + "\n  ".join(problems)
            + "\nkeep those fields at the checkpoint's values (drop the override)")


def _video_factory(env_factory: EnvFactory | None, eval_cfg: EvalConfig) -> EnvFactory | None:
    """The videos show the perturbed scenes the evaluation played (``eval.perturb``)."""
    if not active_factors(eval_cfg.perturb):
        return env_factory
    return perturbed_factory(env_factory or default_env_factory(), eval_cfg.perturb)


def evaluate_checkpoint(cfg: EvalRunConfig, *, env_factory: EnvFactory | None = None,
                        policy_factory: PolicyFactory | None = None) -> dict[str, Any]:
    """Rebuild the checkpoint's policy, evaluate it with ``cfg.eval`` on ``cfg.env``, write
    the JSON.

    Returns:
        The evaluation metrics, ``episodes`` (per-seed records), ``checkpoint``, ``epoch`` /
        ``step`` at which it was saved, ``trained_on`` / ``evaluated_on`` (suite, task,
        camera) and ``env_overrides`` (the fields that differ from the checkpoint's env).

    Raises:
        ConfigError: invalid options (missing checkpoint, bad ``eval.*``, ...).
        IncompatibleEnvError: an ``env.*`` override the policy cannot take.
    """
    path = checkpoint_file(cfg.checkpoint)
    run_root = path.parent.parent
    given, as_dir = output_target(cfg.output)  # "results/": a directory, even a new one
    out_dir = (given if as_dir else given.parent) if given else run_root / "eval"
    check_eval_config(cfg.eval, cfg.device, str(path), out_dir)
    if given is not None and (problems := output_problems(given, path)):
        raise ConfigError(problems)  # nothing a user has is ever replaced
    # the JSON and a few MB per video, checked before the rollouts (not after them)
    check_free_space(out_dir, (1 + 4 * cfg.eval.videos) * MB, what="evaluation results",
                     option="output")
    payload = load_checkpoint(path)  # verifies the digest: a damaged file is refused
    if problem := stage1_problem(payload, cfg.checkpoint, "evaluated"):
        raise CheckpointMismatchError(problem)
    bc_cfg = without_weight_sources(bc_config_from_dict(payload["config"]))
    trained = resolve_env_config(bc_cfg.env)
    target, changed = _target_env(trained, cfg.env)
    overlap = eval_seed_overlap(bc_cfg.data, cfg.eval)
    if overlap and "task" not in changed and "suite" not in changed:
        warnings.warn(f"{overlap}. This evaluation goes on, but its success rate is not a "
                      "held-out score", UserWarning, stacklevel=2)
    print(f"trained on {_describe(trained)}, evaluating on {_describe(target)}"
          + (f" (env overrides: {changed})" if changed else ""), flush=True)
    if policy_factory is None:  # sizes from the env's specs
        policy_factory = functools.partial(make_policy_default, env_factory=env_factory)
    policy = policy_factory(bc_cfg).to(cfg.device)
    load_model_state(policy, payload["model"])
    check_compatible(policy, trained, target, env_factory)
    try:  # a task_id policy knows its training tasks only
        check_instructions(policy, task_instructions(target.suite, list(target.tasks)))
    except UnknownInstructionError as err:
        raise ConfigError([f"env.task={task_label(target)}: {err}"]) from None
    result = evaluate(policy, target, cfg.eval, env_factory=env_factory)
    counters = payload["counters"]
    result |= {"checkpoint": str(path), "epoch": counters["epoch"], "step": counters["step"],
               "trained_on": _where(trained), "evaluated_on": _where(target),
               "env_overrides": changed}
    out = _output_file(path, result, target, given, as_dir)
    write_json_atomic(result, out)  # first: the results survive a video that fails
    if cfg.eval.videos:  # beside the JSON, in a folder of this evaluation's own
        result["videos"] = _write_videos(policy, target, cfg.eval, out, env_factory)
        write_json_atomic(result, out)
    result["output"] = str(out)
    return result


def _output_file(path: Path, result: dict[str, Any], target: EnvConfig, given: Path | None,
                 as_dir: bool) -> Path:
    """The results' JSON: ``output=`` itself, or a new file named after the checkpoint, the
    env and the time in ``output=``'s directory (default: the run's ``eval/``)."""
    tag = f"{path.stem}_{task_label(target)}_{target.camera}"
    if "perturbation" in result:  # eval.perturb: the factor names the file too
        tag += f"_{result['perturbation']['factor']}"
    stamped = f"{tag}_{datetime.now():%Y-%m-%d_%H-%M-%S}"
    if given is None or as_dir:
        return unused_path((given or path.parent.parent / "eval") / f"{stamped}.json")
    return unused_path(given)  # only if another process created it meanwhile


def _target_env(trained: EnvConfig, overrides: Any) -> tuple[EnvConfig, dict[str, Any]]:
    """The evaluation env (resolved) and the overrides that changed it, once valid.

    Raises:
        ConfigError: the overridden env is invalid (an unknown task, a task list whose
            defaults differ, ...).
    """
    target, changed = evaluation_env(trained, overrides)
    # the config boundary: a task list checked, with the defaults its tasks share, or why not
    target, problems = settle_task_list(target)
    problems = problems or env_problems(target)
    if not problems and "task" in changed:
        for task in target.tasks:
            try:
                get_suite(target.suite).task_name(task)
            except ValueError as err:
                problems.append(f"env.task={task!r}: {err}")
    if problems:
        raise ConfigError(problems)
    return resolve_env_config(target), changed


def _write_videos(policy: Any, target: EnvConfig, eval_cfg: EvalConfig, out: Path,
                  env_factory: EnvFactory | None) -> list[str]:
    """The evaluation's videos beside its JSON ``out``, in a folder of their own."""
    try:
        videos = record_videos(policy, target, eval_seeds(eval_cfg)[: eval_cfg.videos],
                               unused_path(out.parent / "videos" / out.stem),
                               stop_on_success=eval_cfg.stop_on_success,
                               env_factory=_video_factory(env_factory, eval_cfg))
    except OSError as err:  # a full disk shows up as ENOSPC or a broken ffmpeg pipe
        raise OSError(err.errno, f"writing the evaluation videos failed ({err}); the "
                      f"results are saved in {out} (without videos). Free space, or "
                      "set eval.videos=0") from err
    return [str(v) for v in videos]
