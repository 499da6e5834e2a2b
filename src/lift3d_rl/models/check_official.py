"""Does the released ``lift3d_clip_base.pth`` already contain its stage-1 LoRA delta?

The official ``LinearLoRA`` merges its delta into ``weight`` in place whenever the module is
in ``eval()``; a file saved that way holds ``W + s B A`` and the official loader (and our
converter, which reproduces it) adds the delta a second time. This compares the stored
q/k/v weights with OpenAI CLIP's ``in_proj_weight`` rows in ``ViT-B-32.pt``::

    lift3d-check-official          # files from the hub cache / hub
    lift3d-check-official --checkpoint lift3d_clip_base.pth --clip ViT-B-32.pt

(or ``python -m lift3d_rl.models.check_official``)
and prints the three distances and a verdict (``unmerged``, ``merged``, ``no-delta``,
``differs``; see :class:`lift3d_rl.models.official.LoraCheck`).
"""

from __future__ import annotations

from collections.abc import Sequence

from lift3d_rl import console
from lift3d_rl.models import official

_VERDICTS = {
    "unmerged": "the file holds OpenAI CLIP's q/k/v; the LoRA delta is added once "
    "(official loader and this converter agree with the intended model)",
    "merged": "the file's q/k/v already contain the LoRA delta; the official loader (and, "
    "to reproduce it, this converter) adds it a second time",
    "no-delta": "LoRA B is zero: nothing to double-count",
    "differs": "the q/k/v base weights are not OpenAI CLIP's (trained, or another CLIP); "
    "the question cannot be settled from CLIP",
}


def main(argv: Sequence[str] | None = None) -> int:
    """``lift3d-check-official [--checkpoint F] [--clip F]``: print the distances, verdict."""
    parser = console.command_parser(
        "lift3d-check-official", "lift3d_rl.models.check_official",
        "Does lift3d_clip_base.pth already hold its LoRA delta? Compares its q/k/v "
        "with OpenAI CLIP's (ViT-B-32.pt).",
    )
    parser.add_argument("--checkpoint", help=f"{official.OFFICIAL_CHECKPOINT} (default: hub)")
    parser.add_argument("--clip", help=f"{official.OFFICIAL_CLIP} (default: next to it, or hub)")
    args = parser.parse_args(argv)
    try:
        ckpt = args.checkpoint or official.official_checkpoint_file()
        clip = args.clip or official.official_clip_file(args.checkpoint)
        state = official.read_official_checkpoint(ckpt)
        result = official.check_lora_delta(state, official.clip_state(clip))
    except (OSError, RuntimeError, ValueError) as err:  # incl. WeightsUnavailableError
        return console.fail(f"{err}\n(or pass local files: --checkpoint F --clip F)")
    console.emit(
        f"{ckpt}\n  max |W - W_clip|           = {result.to_clip:.3e}\n"
        f"  max |W - (W_clip + sBA)|   = {result.to_clip_plus_delta:.3e}\n"
        f"  max |sBA| (LoRA delta)     = {result.delta:.3e}\n"
        f"verdict: {result.verdict}: {_VERDICTS[result.verdict]}"
    )
    return console.OK


if __name__ == "__main__":
    raise SystemExit(main())
