"""The task's instruction on every step, as TorchRL's VLA envs emit it."""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.data import Composite, NonTensor

from lift3d_rl import keys
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["LanguageInstruction"]


class LanguageInstruction(ObservationStepTransform):
    """Write the constant ``language_instruction`` string on reset and on every step.

    The key and layout are TorchRL's VLA convention (a ``NonTensor`` string at the root,
    :data:`torchrl.data.vla.INSTRUCTION_KEY`, as ``LiberoWrapper`` emits it), so a
    conditioned policy reads the same key from an env step and from a demonstration
    batch (:func:`lift3d_rl.data.load_split` puts the dataset's instruction back).

    Args:
        instruction: the task's text (:func:`lift3d_rl.envs.instructions.task_instruction`).
        out_key: where to write it.

    Examples:
        >>> t = LanguageInstruction("press the red button")
        >>> t(TensorDict({}, []))["language_instruction"]
        'press the red button'
    """

    def __init__(self, instruction: str, *, out_key: str = keys.LANGUAGE_INSTRUCTION) -> None:
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError(f"the instruction must be a non-empty string; got {instruction!r}")
        super().__init__(in_keys=[], out_keys=[out_key])
        self.instruction = instruction

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set_non_tensor(self.out_keys[0], self.instruction)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = NonTensor(
            shape=observation_spec.shape, example_data=self.instruction,
            device=observation_spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.instruction!r})"
