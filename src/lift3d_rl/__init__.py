"""lift3d_rl: Lift3D (CVPR 2025) as a TorchRL environment-and-trainer composition.

Importing the package is cheap: no simulator, no backbone and no GL context is touched.
torch, tensordict and torchrl are imported first on purpose: with a CUDA torch build,
importing mujoco before them while ``MUJOCO_GL=osmesa`` crashes inside triton. Without
torch (a robot that only runs the policy client, :mod:`lift3d_rl.serve.client`) the
package still imports.
"""

from __future__ import annotations

try:
    import tensordict  # noqa: F401  (import order, see module docstring)
    import torch  # noqa: F401
    import torchrl  # noqa: F401
except ImportError:  # the client side needs none of them
    pass

__version__ = "0.1.0"

__all__ = ["__version__"]
