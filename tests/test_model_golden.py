"""Golden regression test for the lifted ViT policy (tiny backbone, random init, seed 0).

The expected outputs in ``tests/golden/lift3d_tiny.json`` are this project's own forward
pass for a fixed seed and input. A change that alters them (tokenizer, lifting, backbone
wiring, head, initialisation order) fails here. When such a change is intentional,
regenerate the file and say why in the commit message::

    python tests/test_model_golden.py --regenerate
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import EncoderConfig, EnvConfig, HeadConfig, PolicyConfig
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.models import make_policy

GOLDEN = Path(__file__).parent / "golden" / "lift3d_tiny.json"


def _outputs() -> dict[str, list]:
    env_cfg = EnvConfig(num_points=256)
    cfg = PolicyConfig(
        encoder=EncoderConfig(name="lift3d", backbone="tiny", num_tokens=32, knn=16, update="full"),
        head=HeadConfig(name="mlp", hidden=[64, 64]),
    )
    torch.manual_seed(0)
    policy = make_policy(cfg, env_cfg, action_dim=4, state_dim=4).eval()  # MetaWorld's specs
    policy.reset_out_keys()  # keep the intermediates for comparison
    gen = torch.Generator().manual_seed(1)
    box = resolve_env_config(env_cfg)
    low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
    points = low + (high - low) * torch.rand(2, env_cfg.num_points, 3, generator=gen)
    state = torch.rand(2, 4, generator=gen)
    td = TensorDict({keys.POINT_CLOUD: points, keys.ROBOT_STATE: state}, batch_size=[2])
    with torch.no_grad():
        out = policy(td)
    return {
        "action": out[keys.ACTION].tolist(),
        "embedding": out[keys.EMBEDDING].tolist(),
        "centers": out[keys.CENTERS].tolist(),
    }


def test_lifted_vit_matches_golden_outputs():
    expected = json.loads(GOLDEN.read_text())
    actual = _outputs()
    assert expected.keys() == actual.keys()
    for name in expected:
        torch.testing.assert_close(
            torch.tensor(actual[name]), torch.tensor(expected[name]), rtol=1e-4, atol=1e-5,
            msg=lambda m, name=name: f"{name} differs from {GOLDEN.name}: {m}",
        )


if __name__ == "__main__" and "--regenerate" in sys.argv:
    GOLDEN.parent.mkdir(exist_ok=True)
    tmp = GOLDEN.with_suffix(".tmp")
    tmp.write_text(json.dumps(_outputs()))
    tmp.replace(GOLDEN)
    print(f"wrote {GOLDEN}")
