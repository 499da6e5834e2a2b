"""Training windows over demonstration episodes: observation history and action chunks.

A diffusion policy (DP3) trains on samples that hold, for a current step ``t`` of an
episode, the observations of steps ``t - obs_steps + 1 .. t`` and the demonstrated actions
of ``t - obs_steps + 1 .. t - obs_steps + horizon``. Windows never cross an episode
boundary: a history that reaches before the episode's first step repeats that step (what
:class:`lift3d_rl.envs.transforms.ObservationHistory` does online after a reset), and an
action sequence that runs past the last step repeats the last action (DP3's
``SequenceSampler`` padding). As in DP3, the current step runs over
``0 .. L - action_steps`` of an episode of ``L`` steps (the last ``action_steps - 1``
steps would only pad).

Examples:
    >>> import torch
    >>> episode = torch.tensor([0, 0, 0, 0, 1, 1, 1])
    >>> w = episode_windows(episode, obs_steps=2, horizon=4, action_steps=2)
    >>> w.current.tolist()
    [0, 1, 2, 4, 5]
    >>> w.history.tolist()
    [[0, 0], [0, 1], [1, 2], [4, 4], [4, 5]]
    >>> w.actions.tolist()
    [[0, 0, 1, 2], [0, 1, 2, 3], [1, 2, 3, 3], [4, 4, 5, 6], [4, 5, 6, 6]]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from lift3d_rl import keys


@dataclass(frozen=True)
class Windows:
    """Indices into the flat steps of a dataset, one row per training sample.

    Attributes:
        current: ``(W,)`` the sample's current step.
        history: ``(W, obs_steps)`` the observation steps, oldest first.
        actions: ``(W, horizon)`` the action steps, starting at the oldest observation.
    """

    current: torch.Tensor
    history: torch.Tensor
    actions: torch.Tensor


def episode_windows(episode: torch.Tensor, obs_steps: int, horizon: int,
                    action_steps: int) -> Windows:
    """Window indices for flat steps whose episodes are contiguous runs of ``episode``.

    Args:
        episode: ``(T,)`` or ``(T, 1)`` episode id of every step, each episode contiguous and
            in step order (the demonstration datasets' layout).
        obs_steps: observation steps per sample (``>= 1``).
        horizon: action steps per sample (``>= obs_steps - 1 + action_steps``).
        action_steps: actions executed per prediction (``>= 1``).

    Returns:
        :class:`Windows`.

    Raises:
        ValueError: bad sizes, or an episode id that reappears after another episode.
    """
    if obs_steps < 1 or action_steps < 1 or horizon < obs_steps - 1 + action_steps:
        raise ValueError(
            f"need obs_steps >= 1, action_steps >= 1 and horizon >= obs_steps - 1 + "
            f"action_steps; got obs_steps={obs_steps}, horizon={horizon}, "
            f"action_steps={action_steps}"
        )
    ep = episode.reshape(-1)
    n = ep.numel()
    if n == 0:
        raise ValueError("no steps to build windows from")
    change = torch.ones(n, dtype=torch.bool, device=ep.device)
    change[1:] = ep[1:] != ep[:-1]
    starts = change.nonzero().flatten()
    if torch.unique(ep).numel() != starts.numel():
        raise ValueError("episode ids are not contiguous runs; sort the steps by episode")
    ends = torch.cat([starts[1:], torch.tensor([n], device=ep.device)])
    rows = []
    for start, end in zip(starts.tolist(), ends.tolist(), strict=True):
        last_current = max(start, end - action_steps)
        cur = torch.arange(start, last_current + 1, device=ep.device)
        offsets = torch.arange(-(obs_steps - 1), -(obs_steps - 1) + horizon, device=ep.device)
        seq = (cur[:, None] + offsets[None]).clamp(start, end - 1)
        rows.append((cur, seq[:, :obs_steps], seq))
    cur, hist, act = (torch.cat(parts) for parts in zip(*rows, strict=True))
    return Windows(cur, hist, act)


def sequence_samples(steps: TensorDictBase, obs_keys: Sequence[NestedKey],
                     history_keys: Sequence[NestedKey], obs_steps: int, horizon: int,
                     action_steps: int, *, action_key: NestedKey = keys.ACTION,
                     target_key: NestedKey = keys.ACTION_HORIZON,
                     episode_key: NestedKey = keys.EPISODE) -> TensorDict:
    """Materialise the training samples of a diffusion policy from flat demo steps.

    Args:
        steps: flat steps, batch ``[T]``, with ``obs_keys``, ``action_key`` and
            ``episode_key`` (``(T, 1)`` int64).
        obs_keys: per-step observations to stack (e.g. ``point_cloud``, ``robot_state``).
        history_keys: where each stacked observation goes (``(W, obs_steps, *shape)``).
        obs_steps: see :func:`episode_windows`.
        horizon: see :func:`episode_windows`.
        action_steps: see :func:`episode_windows`.
        action_key: the demonstrated action, ``(T, A)``.
        target_key: where the action sequence goes, ``(W, horizon, A)``.
        episode_key: the episode id of each step.

    Returns:
        TensorDict of batch ``[W]`` with ``history_keys``, ``target_key``, and
        ``episode``/``step_count`` of the current step when ``steps`` has them.
    """
    if len(obs_keys) != len(history_keys):
        raise ValueError("obs_keys and history_keys must have the same length")
    missing = [k for k in (*obs_keys, action_key, episode_key) if k not in steps.keys(True)]
    if missing:
        raise KeyError(f"the demonstration steps lack {missing}; recollect them")
    w = episode_windows(steps.get(episode_key), obs_steps, horizon, action_steps)
    out = TensorDict({}, batch_size=[w.current.numel()], device=steps.device)
    for src, dst in zip(obs_keys, history_keys, strict=True):
        out.set(dst, steps.get(src)[w.history])
    out.set(target_key, steps.get(action_key)[w.actions])
    for k in (episode_key, keys.STEP):
        if k in steps.keys(True):
            out.set(k, steps.get(k)[w.current])
    return out
