"""Look at a dataset's episodes: PNG sheet, MP4 and PLY clouds, or the rerun viewer.

    python recipes/visualize.py data/demos/button-press_corner_1024pts_224px
    python recipes/visualize.py data/demos/reach_corner2_1024pts_224px/val --episode 2
    python recipes/visualize.py runs/quickstart/<date>          # the dataset it trained on
    python recipes/visualize.py <dataset> --rerun               # pip install 'lift3d_rl[viz]'
    python recipes/visualize.py <dataset> --rerun-save ep0.rrd  # a file for `rerun ep0.rrd`

Writes ``episode<E>.png`` (frames: camera image when stored, the point cloud from a
three-quarter and a top view coloured by height; actions and robot state below),
``episode<E>.mp4`` and ``episode<E>_t<step>.ply`` under ``--out`` (default
``viz/<dataset name>/<split>``). See :mod:`lift3d_rl.data.view`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from lift3d_rl.data.storage import DatasetError
    from lift3d_rl.data.view import export_episode, log_rerun, resolve_dataset

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("path", help="a dataset directory, one of its splits, or a run dir")
    parser.add_argument("--episode", type=int, default=0, help="episode index (default 0)")
    parser.add_argument("--split", default="train", help="train or val (default train)")
    parser.add_argument("--task", help="which task of a multi-task run directory")
    parser.add_argument("--frames", type=int, default=4, help="frames on the sheet (4)")
    parser.add_argument("--out", help="output folder (default viz/<dataset>/<split>)")
    parser.add_argument("--no-video", action="store_true", help="skip the MP4")
    parser.add_argument("--rerun", action="store_true", help="open the rerun viewer")
    parser.add_argument("--rerun-save", metavar="FILE.rrd", help="write a rerun recording")
    args = parser.parse_args(argv)
    try:
        if args.rerun or args.rerun_save:
            log_rerun(args.path, episode=args.episode, split=args.split,
                      save=args.rerun_save, task=args.task)
            return 0
        root, split = resolve_dataset(args.path, args.split, args.task)
        out = Path(args.out) if args.out else Path("viz") / root.name / split
        for path in export_episode(root, out, episode=args.episode, split=split,
                                   frames=args.frames, video=not args.no_video):
            print(f"wrote {path}")
    except (FileNotFoundError, ValueError, ImportError, DatasetError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
