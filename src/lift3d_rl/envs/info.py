"""Info-dict reader that turns MetaWorld's python-float ``info["success"]`` into a bool."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs.gym_like import BaseInfoDictReader

from lift3d_rl import keys

__all__ = ["SuccessReader"]


class SuccessReader(BaseInfoDictReader):
    """Write ``success`` ``(1,)`` bool from ``info["success"]`` (0.0/1.0 floats in MetaWorld).

    TorchRL's default reader fails on python floats; this one also tolerates the empty
    info dict returned at reset (success is then False).

    Args:
        info_key: the info entry to read.
        out_key: tensordict key to write.
    """

    def __init__(self, info_key: str = "success", out_key: str = keys.SUCCESS) -> None:
        self.info_key = info_key
        self.out_key = out_key

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        value = bool(info_dict.get(self.info_key, 0.0)) if info_dict else False
        tensordict.set(
            self.out_key, torch.tensor([value], dtype=torch.bool, device=tensordict.device)
        )
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return Composite({self.out_key: Categorical(2, shape=(1,), dtype=torch.bool)}, shape=())
