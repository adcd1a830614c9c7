"""``l2d corpus bvh BVH AUDIO LABELS OUT_DIR``: add a BVH take, its music and its figure
labels to a corpus (a new one, or an existing one as a further piece).

LABELS formats
--------------
JSON (``.json``)::

    {"meter": 3,                                  # beats per bar (default: --meter)
     "bars": [t_0, t_1, ..., t_T],                # T+1 bar boundaries, seconds of AUDIO time
     "figures": [{"label": "W-22-1", "bars": 1}, {"label": "W-5-1", "bars": 2}, ...],
     "beats": [[time_s, position_in_bar], ...]}   # optional

``figures`` may be replaced by ``"labels": ["A", "B", ...]`` (one label per bar, each a
one-bar figure). This is the corpus ``piece.json`` layout, so a piece's own bars and
figures can be copied in.

Text (any other suffix): one line per figure, ``start_s label [n_bars]``, then a last
line with only the end time ``end_s``; a figure of ``n_bars`` bars is split into n equal
bars. ``#`` starts a comment. Example::

    0.52  W-0-2
    2.61  W-22-1
    4.70  W-5-1  2
    8.88

The labels are validated like a corpus piece.json (meter 1-16, increasing bar times,
label count = bar count, bars within the audio); a problem names LABELS and the field.

Motion time: BVH frame k is at audio time ``offset_s + k / fps`` (``--offset-s``,
default 0); some frame must fall inside the bars. ``--fps`` (> 0) resamples the motion
(e.g. CMU 120 fps -> 30; angles are interpolated on their unwrapped values); leave it out
to keep the BVH's frame rate. Units: BVH has none; ``--units`` labels the skeleton
(default: ``m`` if the rest skeleton is under 3 units tall, else ``cm``).
"""

from __future__ import annotations

import argparse

from learn2dance.offline.corpus.bvh_import import (  # noqa: F401 - also re-exported here
    ORDERS,
    BvhTake,
    check_meter_option,
    import_bvh,
    read_labels,
    reorder_joints,
)
from learn2dance.realtime.cli.args import add_command
from learn2dance.realtime.paths import check_output_path


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "bvh",
        help="add a BVH take + its audio + figure labels to a corpus",
        description=__doc__,
    )
    p.add_argument("bvh", metavar="BVH", help="motion file (.bvh or .bvh.gz)")
    p.add_argument("audio", metavar="AUDIO", help="music file (wav, flac, ogg, mp3)")
    p.add_argument("labels", metavar="LABELS", help="bar times + figure labels (.json or text)")
    p.add_argument("out_dir", metavar="OUT_DIR", help="corpus directory (created or extended)")
    p.add_argument("--id", help="piece id (default: next free 'bNNN')")
    p.add_argument(
        "--meter",
        type=int,
        default=4,
        help="beats per bar (1-16) if LABELS has none (default 4)",
    )
    p.add_argument(
        "--offset-s", type=float, default=0.0, help="audio time of BVH frame 0, s (default 0)"
    )
    p.add_argument(
        "--fps",
        type=float,
        help="resample the motion to this frame rate, > 0 (default: keep the BVH's rate)",
    )
    p.add_argument("--skeleton", default="bvh", help="skeleton name in the corpus (default 'bvh')")
    p.add_argument("--units", choices=["cm", "m", "mm", "in"], help="length unit of the BVH")
    p.add_argument("--name", help="corpus name for a new corpus (default: OUT_DIR's name)")
    p.add_argument(
        "--reorder",
        choices=["none", "root", "all"],
        default="all",
        help="re-express joint rotations in the Euler order whose middle angle stays "
        "furthest from +-90 deg (gimbal lock) over the take; the rotations and FK are "
        "unchanged. Averaging and differencing Euler angles near gimbal lock fails (the CMU "
        "salsa root sits at ~87 deg in ZYX). Default: all joints",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = check_output_path(args.out_dir, kind="dir", option="OUT_DIR")
    take = BvhTake(
        args.bvh,
        args.audio,
        args.labels,
        meter=args.meter,
        offset_s=args.offset_s,
        fps=args.fps,
        units=args.units,
        reorder=args.reorder,
    )
    added = import_bvh(take, out, piece_id=args.id, skeleton=args.skeleton, name=args.name)
    print(
        f"added piece {added.piece_id} to {out}: {added.n_bars} bars, {added.n_figures} "
        f"figures, {added.n_frames} frames at {added.fps:g} fps, skeleton {added.skeleton!r} "
        f"({added.units})"
    )
    return 0
