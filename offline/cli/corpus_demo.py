"""``l2d corpus demo OUT_DIR``: write the built-in procedural dance corpus."""

from __future__ import annotations

import argparse
import sys
import time

from learn2dance.realtime.cli.args import SEED_MAX, seed_type
from learn2dance.realtime.paths import check_output_path


def register(csub: argparse._SubParsersAction) -> None:
    p = csub.add_parser(
        "demo",
        help="write the built-in procedural dance corpus",
        description="Synthesize the built-in procedural corpus (music in 3/4 and 4/4 at "
        "70-140 BPM built from 8 melodic/harmonic bar patterns; a 21-joint dancer "
        "performing 12 figures at 30 fps; a designed many-to-many pattern/figure mapping "
        "and figure grammar recorded as ground truth in corpus.json). Deterministic: the "
        "same --seed gives byte-identical files. Format: docs/corpus-format.md.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("out_dir", metavar="OUT_DIR", help="directory to write (created if missing)")
    p.add_argument("--seed", type=seed_type, default=0, help=f"random seed (integer 0..{SEED_MAX})")
    p.add_argument(
        "--pieces",
        type=int,
        default=16,
        help="number of pieces, each 24-64 bars (16 pieces: about 25 min of audio)",
    )
    p.add_argument(
        "--sample-rate", type=int, default=22050, help="audio sample rate of the WAV files (Hz)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.offline.cli.corpus import print_summary
    from learn2dance.offline.corpus.demo import generate_demo_corpus
    from learn2dance.offline.corpus.format import load_corpus, summarize

    check_output_path(args.out_dir, kind="dir", option="OUT_DIR")
    t0 = time.perf_counter()

    def progress(i: int, n: int, pid: str) -> None:
        print(f"[{i}/{n}] {pid} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)

    out = generate_demo_corpus(
        args.out_dir,
        seed=args.seed,
        n_pieces=args.pieces,
        sample_rate=args.sample_rate,
        progress=progress,
    )
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    print_summary(summarize(load_corpus(out)))
    return 0
