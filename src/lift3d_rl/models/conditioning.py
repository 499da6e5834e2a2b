"""Task conditioning: the policy is told which task it does, by the task's instruction.

``policy.conditioning`` picks what the instruction (the ``language_instruction`` string
the env stack emits and the demo datasets carry, :data:`lift3d_rl.keys.LANGUAGE_INSTRUCTION`)
becomes:

* ``none``: nothing (the paper's policy; every preset);
* ``task_id``: a learned embedding per training task (``nn.Embedding``, size
  ``policy.condition_dim``). Only the training tasks' instructions have one: any other
  instruction is an :class:`UnknownInstructionError`;
* ``text``: the frozen CLIP text embedding of the instruction, from the text tower stage 1
  uses for its affordance maps (``policy.text_model``, CLIP ViT-B/32 by default, unit
  norm, :meth:`~lift3d_rl.models.mae.clip.ClipAttention.text_embeddings`). The training
  tasks' embeddings are computed once per process (:func:`text_embeddings` caches them
  per model and text) and kept in the policy's state dict (buffer ``table``), so a
  checkpoint carries them; any other instruction is embedded when first seen, so a new
  instruction needs no retraining of the embedding.

``policy.condition_at`` picks where the condition enters (every place starts close to the
unconditioned policy):

* ``film``: FiLM (Perez et al., AAAI 2018) on the embedding the head reads,
  ``e * (1 + gamma(c)) + beta(c)``, with ``gamma``/``beta`` one zero-initialised Linear;
* ``concat``: ``[e, W c]`` at the head input (the head grows by ``condition_dim``);
* ``token``: ``W c`` appended to the lifted ViT's sequence as one more token (no
  position; the Lift3D encoder only), so attention carries it to the class token.

The pieces are TensorDict modules inserted by :func:`conditioned_modules` into the chain
:func:`~lift3d_rl.models.policy.make_policy` builds; the policy then also reads
``language_instruction``.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from typing import Any, cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

from lift3d_rl.keys import CONDITION_TOKEN, EMBEDDING, LANGUAGE_INSTRUCTION, TOKENS
from lift3d_rl.models.encoders.lift3d import Lift3DEncoder
from lift3d_rl.models.mae.clip import load_clip

__all__ = [
    "CONDITIONINGS",
    "CONDITION_PLACES",
    "Conditioner",
    "InstructionConditioning",
    "TaskIdEmbedding",
    "TextEmbedding",
    "UnknownInstructionError",
    "check_instructions",
    "check_text_length",
    "conditioned_modules",
    "conditioning_problems",
    "instruction_list",
    "text_embeddings",
]

CONDITIONINGS = ("none", "task_id", "text")
CONDITION_PLACES = ("film", "concat", "token")


class UnknownInstructionError(ValueError):
    """A ``task_id`` policy met an instruction it was not trained on."""


def conditioning_problems(cfg: Any, prefix: str = "policy") -> list[str]:
    """The conditioning options of a :class:`~lift3d_rl.config.PolicyConfig` that cannot
    work, each naming its option (checked before any work)."""
    out = []
    if cfg.conditioning not in CONDITIONINGS:
        out.append(f"{prefix}.conditioning={cfg.conditioning!r}: expected one of "
                   f"{list(CONDITIONINGS)}")
        return out
    if cfg.conditioning == "none":
        return out
    if cfg.condition_at not in CONDITION_PLACES:
        out.append(f"{prefix}.condition_at={cfg.condition_at!r}: expected one of "
                   f"{list(CONDITION_PLACES)}")
    if int(cfg.condition_dim) < 1:
        out.append(f"{prefix}.condition_dim={cfg.condition_dim}: must be >= 1")
    if cfg.name != "feedforward":
        out.append(f"{prefix}.conditioning={cfg.conditioning!r} works with "
                   f"{prefix}.name=feedforward only (got {cfg.name!r}); set "
                   f"{prefix}.conditioning=none")
    if cfg.condition_at == "token" and cfg.encoder.name != "lift3d":
        out.append(f"{prefix}.condition_at=token appends a token to the lifted ViT's sequence, "
                   f"which the {cfg.encoder.name!r} encoder does not have: use the lift3d "
                   f"encoder or {prefix}.condition_at=film (or concat)")
    return out


# --- the instruction of every sample -----------------------------------------------------
def instruction_list(value: Any, count: int) -> list[str]:
    """``count`` instruction strings from what a TensorDict holds under the key.

    A single string (``NonTensorData``: the same instruction for the whole batch) is
    repeated; a ``NonTensorStack`` or (nested) list is flattened in batch order.

    Raises:
        ValueError: the number of strings is not ``count``.
    """
    if hasattr(value, "tolist") and not isinstance(value, str):
        value = value.tolist()
    if isinstance(value, str):
        return [value] * count
    flat: list[str] = []
    stack = [value]
    while stack:  # depth-first, in order
        item = stack.pop()
        if isinstance(item, str):
            flat.append(item)
        else:
            stack.extend(reversed(list(item)))
    if len(flat) != count:
        raise ValueError(f"{len(flat)} instructions for a batch of {count} samples")
    return flat


# --- instruction -> condition vector ------------------------------------------------------
class TaskIdEmbedding(nn.Module):
    """One learned vector per training instruction (in the order of ``instructions``).

    Args:
        instructions: the training tasks' instructions.
        dim: embedding size.
        tasks: the task names (for the error message), parallel to ``instructions``.
    """

    def __init__(self, instructions: Sequence[str], dim: int,
                 tasks: Sequence[str] | None = None) -> None:
        super().__init__()
        if len(set(instructions)) != len(instructions):
            raise ValueError(f"two tasks share an instruction: {list(instructions)}; "
                             "policy.conditioning=task_id needs one instruction per task")
        self.instructions = list(instructions)
        self.tasks = list(tasks) if tasks is not None else list(instructions)
        self.index = {t: i for i, t in enumerate(self.instructions)}
        self.table = nn.Embedding(len(self.instructions), dim)
        self.dim = dim

    def check(self, texts: Sequence[str]) -> None:
        """Raise :class:`UnknownInstructionError` for an instruction without an embedding."""
        unknown = sorted({t for t in texts if t not in self.index})
        if unknown:
            known = ", ".join(f"{k} ({v!r})" for k, v in zip(self.tasks, self.instructions,
                                                            strict=True))
            raise UnknownInstructionError(
                f"this policy (policy.conditioning=task_id) has an embedding for its training "
                f"tasks only: {known}; it got {unknown}. Evaluate it on one of those tasks, "
                "or train with policy.conditioning=text, whose CLIP embedding takes any "
                "instruction")

    def forward(self, texts: Sequence[str]) -> torch.Tensor:
        """``(len(texts), dim)``."""
        self.check(texts)
        idx = torch.tensor([self.index[t] for t in texts], device=self.table.weight.device)
        return self.table(idx)


class TextEmbedding(nn.Module):
    """Frozen CLIP text embeddings: the training instructions' in a buffer, others on demand.

    Args:
        instructions: the training tasks' instructions (embedded now, kept in ``table``).
        text_model: CLIP hub id or local directory (``policy.text_model``).
    """

    table: torch.Tensor  # a buffer (torch types module attributes as Tensor | Module)

    def __init__(self, instructions: Sequence[str], text_model: str) -> None:
        super().__init__()
        self.text_model = text_model
        self.instructions = list(dict.fromkeys(instructions))
        self.index = {t: i for i, t in enumerate(self.instructions)}
        self.register_buffer("table", text_embeddings(text_model, self.instructions))
        self.dim = int(self.table.shape[-1])
        self._others: dict[str, torch.Tensor] = {}

    def forward(self, texts: Sequence[str]) -> torch.Tensor:
        """``(len(texts), dim)`` unit-norm embeddings (no gradient).

        An empty (or blank) instruction is embedded, as CLIP embeds any text, but with a
        warning: the embedding of no text names no task, so the policy acts on a condition
        it was never trained with.
        """
        if any(not t.strip() for t in texts):
            example = f", e.g. {self.instructions[0]!r}" if self.instructions else ""
            warnings.warn(
                "an empty language instruction reached a text-conditioned policy "
                "(policy.conditioning=text): it acts on CLIP's embedding of no text, which "
                f"names no task. Give the task's instruction (language_instruction{example})",
                stacklevel=2)
        if all(t in self.index for t in texts):
            idx = torch.tensor([self.index[t] for t in texts], device=self.table.device)
            return self.table[idx]
        new = [t for t in dict.fromkeys(texts) if t not in self.index and t not in self._others]
        if new:
            for t, e in zip(new, text_embeddings(self.text_model, new), strict=True):
                self._others[t] = e
        rows = [self.table[self.index[t]] if t in self.index
                else self._others[t].to(self.table.device) for t in texts]
        return torch.stack(rows)


@functools.cache
def _text_tower(text_model: str) -> Any:
    return load_clip(text_model, used_for="policy.conditioning=text",
                     local_key="policy.text_model", instead="policy.conditioning=task_id")


_CACHE: dict[tuple[str, str], torch.Tensor] = {}


def text_embeddings(text_model: str, texts: Sequence[str]) -> torch.Tensor:
    """``(len(texts), E)`` unit-norm CLIP text embeddings, each computed once per process.

    Each text goes through the tower on its own (no padding), exactly as
    ``ClipAttention.text_embeddings([text])`` embeds it; the result is cached per
    ``(text_model, text)``.

    Raises:
        ClipUnavailableError: the model cannot be loaded (the message names the ways out).
        ValueError: a text longer than the text tower's context (CLIP: 77 tokens).
    """
    missing = [t for t in dict.fromkeys(texts) if (text_model, t) not in _CACHE]
    if missing:
        tower = _text_tower(text_model)
        for t in missing:
            check_text_length(tower, t)
        for t in missing:
            _CACHE[(text_model, t)] = tower.text_embeddings([t])[0].detach().cpu()
    if not texts:
        return torch.zeros(0, 0)
    return torch.stack([_CACHE[(text_model, t)] for t in texts])


def check_text_length(tower: Any, text: str) -> None:
    """Raise a ValueError naming the limit when ``text`` is more tokens than the CLIP text
    tower's context holds (77 for CLIP), instead of truncating it silently or letting
    transformers fail on a position index."""
    limit = int(tower.model.config.text_config.max_position_embeddings)
    count = len(tower.tokenizer(text, truncation=False, verbose=False)["input_ids"])
    if count > limit:
        raise ValueError(
            f"the instruction is {count} tokens ({len(text.split())} words) but the CLIP text "
            f"model of policy.conditioning=text reads at most {limit} tokens (start and end "
            f"tokens included; CLIP's limit is 77): shorten it, e.g. to the task's one-line "
            f"instruction. It begins {text[:60]!r}")


def check_instructions(policy: nn.Module, instructions: Sequence[str]) -> None:
    """Raise :class:`UnknownInstructionError` if ``policy`` is ``task_id``-conditioned and
    lacks an embedding for one of ``instructions`` (before any rollout)."""
    for module in policy.modules():
        if isinstance(module, TaskIdEmbedding):
            module.check(instructions)


# --- condition vector -> the policy -------------------------------------------------------
class Conditioner(nn.Module):
    """Instruction strings + the tensor they condition -> the conditioned tensor.

    Args:
        encoder: :class:`TaskIdEmbedding` or :class:`TextEmbedding`.
        at: ``"film"`` (returns the modulated embedding), ``"concat"`` (the embedding with
            the projected condition appended) or ``"token"`` (returns the ``(*B, 1, width)``
            condition token, the input being the ViT's tokens).
        width: the embedding (film, concat) or token (token) width.
        dim: the projected condition's size for ``concat``.
    """

    def __init__(self, encoder: nn.Module, at: str, width: int, dim: int) -> None:
        super().__init__()
        if at not in CONDITION_PLACES:
            raise ValueError(f"unknown policy.condition_at {at!r}; expected one of "
                             f"{list(CONDITION_PLACES)}")
        self.encoder, self.at, self.width = encoder, at, width
        c = int(cast(Any, encoder).dim)
        if at == "film":
            self.proj = nn.Linear(c, 2 * width)
            nn.init.zeros_(self.proj.weight)  # starts as the identity: e * 1 + 0
            nn.init.zeros_(self.proj.bias)
            self.out_dim = width
        elif at == "concat":
            self.proj = nn.Linear(c, dim)
            self.out_dim = width + dim
        else:
            self.proj = nn.Linear(c, width)
            nn.init.trunc_normal_(self.proj.weight, std=0.02)
            nn.init.zeros_(self.proj.bias)
            self.out_dim = width

    def forward(self, texts: Sequence[str], x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-2] if self.at == "token" else x.shape[:-1]
        n = int(torch.Size(lead).numel())
        cond = self.encoder(instruction_list(texts, n)).to(x.dtype)
        cond = self.proj(cond).reshape(*lead, -1)
        if self.at == "film":
            gamma, beta = cond.chunk(2, dim=-1)
            return x * (1 + gamma) + beta
        if self.at == "concat":
            return torch.cat([x, cond], dim=-1)
        return cond.unsqueeze(-2)


class InstructionConditioning(TensorDictModuleBase):
    """TensorDict wrapper of a :class:`Conditioner`: reads ``language_instruction`` and
    ``in_key``, writes ``out_key``; a missing instruction is an error that says where it
    comes from."""

    def __init__(self, conditioner: Conditioner, in_key: Any, out_key: Any,
                 conditioning: str) -> None:
        super().__init__()
        self.conditioner = conditioner
        self.in_keys = [LANGUAGE_INSTRUCTION, in_key]
        self.out_keys = [out_key]
        self.conditioning = conditioning

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        texts = tensordict.get(LANGUAGE_INSTRUCTION, None)
        if texts is None:
            raise KeyError(
                f"the policy is conditioned (policy.conditioning={self.conditioning}) and "
                f"reads {LANGUAGE_INSTRUCTION!r}, which this TensorDict lacks: envs from "
                "lift3d_rl.envs.make_env emit it and lift3d_rl.data.load_split puts it on "
                f"demo steps; elsewhere set it, e.g. td.set_non_tensor({LANGUAGE_INSTRUCTION!r},"
                " 'press the red button')")
        key = self.in_keys[1]
        tensordict.set(self.out_keys[0], self.conditioner(texts, tensordict.get(key)))
        return tensordict


def conditioned_modules(cfg: Any, encoder: nn.Module, encoder_modules: list[TensorDictModule],
                        *, tasks: Sequence[str], instructions: Sequence[str]
                        ) -> tuple[list[TensorDictModuleBase], int, Conditioner]:
    """The encoder's TensorDict modules with the conditioning put in.

    Args:
        cfg: the policy config (``conditioning``, ``condition_at``, ``condition_dim``,
            ``text_model``).
        encoder: the encoder (``embed_dim``; for ``token`` a Lift3D encoder).
        encoder_modules: its TensorDict chain (ending in ``("policy", "embedding")``).
        tasks: the training tasks, in ``env.task`` order.
        instructions: their instructions (the ``task_id`` vocabulary, in that order).

    Returns:
        The modules up to the head's input, the head's input size, and the conditioner.
    """
    problems = conditioning_problems(cfg)
    if problems:
        raise ValueError("; ".join(problems))
    dim = int(cfg.condition_dim)
    if cfg.conditioning == "task_id":
        table: nn.Module = TaskIdEmbedding(instructions, dim, tasks)
    else:
        table = TextEmbedding(instructions, cfg.text_model)
    if cfg.condition_at == "token":
        if not isinstance(encoder, Lift3DEncoder):
            raise ValueError("policy.condition_at=token needs the lift3d encoder; use film "
                             "or concat")
        lifted = encoder.lifted_vit
        cond = Conditioner(table, "token", lifted.embed_dim, dim)
        tokenize = encoder_modules[0]
        modules: list[TensorDictModuleBase] = [
            tokenize,
            InstructionConditioning(cond, TOKENS, CONDITION_TOKEN, cfg.conditioning),
            TensorDictModule(lifted, in_keys=[*tokenize.out_keys, CONDITION_TOKEN],
                             out_keys=[EMBEDDING]),
        ]
        return modules, int(cast(Any, encoder).embed_dim), cond
    cond = Conditioner(table, cfg.condition_at, int(cast(Any, encoder).embed_dim), dim)
    modules = [*encoder_modules,
               InstructionConditioning(cond, EMBEDDING, EMBEDDING, cfg.conditioning)]
    return modules, cond.out_dim, cond
