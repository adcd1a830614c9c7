"""``l2d corpus ballroom SRC_DIR OUT_DIR --dance W``: import the ballroom data set."""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter

from learn2dance.realtime.errors import CorpusError, ParameterError

#: the importer's progress line for a piece it leaves out
_LEFT_OUT = re.compile(r"^\[\d+/\d+\] (\S+): left out: (.*)$")


#: ``l2d corpus ballroom --help`` description
DESCRIPTION = (
    "Import one dance type of the ballroom data set (choreography/*.json figure "
    "labels, music/<D>/<id>.mp3, skeletons/*.skeletons.json.gz) into a corpus. Beats "
    "are tracked in the music (tempo searched within 0.75-1.33 x the label-implied "
    "tempo); the first figure is anchored at start_pos and the labelled figure "
    "durations (beats) are laid on the tracked beats; a bar is 3 beats (W) or 4 "
    "(C, R, T). Pieces whose label tempo differs from the tracked tempo by more than "
    "--tempo-tol are reported as misaligned and left out. The beat-normalised "
    "skeletons are time-warped onto the tracked beats at --fps and given joint "
    "angles (28-joint hierarchy, see docs/ballroom.md). Pieces with music but no "
    "skeleton, or a skeleton but no music, are imported and flagged. Writes "
    "OUT_DIR/import_report.json (per piece: imported or why not, tempos, bar-to-onset "
    "distance, FK error). If no piece can be imported nothing is written; the error "
    "sums up why the pieces were left out (one line per piece above it)."
)


def _ids(s: str) -> list[int]:
    try:
        return [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--ids must be comma-separated integers, got {s!r}"
        ) from None


def register(csub: argparse._SubParsersAction) -> None:
    p = csub.add_parser(
        "ballroom",
        help="import the ballroom data set (ChoreoNet labels + music + skeletons)",
        description=DESCRIPTION,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "src_dir", metavar="SRC_DIR", help="ballroom data directory (e.g. ../shared/data/ballroom)"
    )
    p.add_argument("out_dir", metavar="OUT_DIR", help="corpus directory to write")
    p.add_argument(
        "--dance",
        required=True,
        default=argparse.SUPPRESS,
        choices=["W", "C", "R", "T"],
        help="dance type: W waltz (3/4), C cha-cha, R rumba, T tango (4/4)",
    )
    p.add_argument(
        "--ids",
        type=_ids,
        default=argparse.SUPPRESS,
        metavar="1,4,...",
        help="import only these dance ids, comma-separated (default: all)",
    )
    p.add_argument(
        "--keep-misaligned",
        action="store_true",
        help="also import pieces whose labels do not fit the audio tempo (flagged 'misaligned')",
    )
    p.add_argument(
        "--require-audio",
        action="store_true",
        help="leave out pieces that have no music (default: import them with bars "
        "from the labels' start/end, flagged 'no_audio')",
    )
    p.add_argument("--fps", type=float, default=30.0, help="output motion frame rate (frames/s)")
    p.add_argument(
        "--tempo-tol",
        type=float,
        default=0.03,
        help="misalignment threshold: largest accepted |tracked/label tempo - 1| (fraction)",
    )
    p.add_argument(
        "--tracker",
        choices=["auto", "l2d", "librosa"],
        default="auto",
        help="beat tracker: l2d = learn2dance.realtime.beats.offline.track_offline, librosa = "
        "librosa.beat.beat_track; auto = both, keep the one whose beats fit a steady tempo best",
    )
    p.add_argument(
        "--skeleton",
        choices=["piece", "shared"],
        default="piece",
        help="piece: one skeleton per piece (its own median bone lengths: closer FK, the "
        "dancers differ in size); shared: one skeleton for the whole corpus. Joint angles are "
        "the same either way",
    )
    p.add_argument(
        "--downbeat",
        choices=["label", "bass"],
        default="label",
        help="bar phase: label = the first figure starts at the tracked beat nearest start_pos; "
        "bass = then shift the labelled sequence by up to half a bar so bar starts fall on the "
        "beat position with the strongest bass onsets (flag 'downbeat_shifted')",
    )
    p.add_argument(
        "--no-ground",
        dest="ground",
        action="store_false",
        help="keep the data's root height (pinned at the pelvis) instead of grounding the "
        "dancer on the floor with planted feet locked (default)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.realtime.extras import require_extra

    require_extra("train", "librosa")
    from learn2dance.offline.corpus.ballroom import import_ballroom

    if args.fps <= 0:
        raise ParameterError(f"--fps must be > 0, got {args.fps}")

    left_out: dict[str, str] = {}

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)
        m = _LEFT_OUT.match(line)
        if m:
            left_out[m.group(1)] = m.group(2)

    try:
        rep = import_ballroom(
            args.src_dir,
            args.out_dir,
            args.dance,
            ids=getattr(args, "ids", None),
            keep_misaligned=args.keep_misaligned,
            require_audio=args.require_audio,
            fps=args.fps,
            tol=args.tempo_tol,
            tracker=args.tracker,
            skeleton=args.skeleton,
            downbeat=args.downbeat,
            ground=args.ground,
            progress=say,
        )
    except CorpusError as e:
        if e.field != "pieces" or not e.message.startswith(f"no {args.dance} piece"):
            raise
        # nothing imported, so no import_report.json is written: say why here instead
        why = Counter(left_out.values())
        reasons = "; ".join(f"{n} x {r}" for r, n in why.most_common())
        raise CorpusError(
            e.path,
            e.field,
            f"no {args.dance} piece could be imported"
            + (f" ({len(left_out)} left out: {reasons})" if left_out else "")
            + "; nothing was written (each piece's reason is on the lines above)",
        ) from e
    print(
        f"ballroom {args.dance}: imported {len(rep['imported'])} pieces into {args.out_dir}: "
        + ", ".join(rep["imported"])
    )
    for pid in rep["imported"]:
        fl = rep["pieces"][pid]["flags"]
        if fl:
            print(f"  flagged   {pid}: {', '.join(fl)}")
    print(f"left out {len(rep['left_out'])} pieces:")
    for pid, why in rep["left_out"].items():
        print(f"  left out  {pid}: {why}")
    print(f"report: {args.out_dir}/import_report.json")
    return 0
