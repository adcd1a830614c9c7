"""``l2d synth``: choreograph and animate a piece of music with a trained model."""

from __future__ import annotations

import argparse
import sys

from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.cli.args import (
    SEED_MAX,
    add_command,
    finite_float,
    int_range,
    seed_type,
)

HELP = """\
Synthesize a dance for AUDIO with the model in MODEL_DIR (trained by `l2d train` on a
corpus with motion): track the bars (or read them with --bars), compute the CSCC music
features per bar, decode a figure per bar with the chosen decoder, generate the joint
angles with the dance figure models H^d, and write

  OUT.json  per bar: index, start_s, duration_s (seconds), label, first_frame; plus mode,
            seed, fps, model, audio, meter, bars_source, duration_s
  OUT.bvh   standard BVH (Blender imports it), OUT fps, as long as the music; before the
            first bar and after the last the first / last pose is held

--bars FILE is JSON: {"bars": [t0, t1, ..., tT]} (T+1 boundaries in s, like a corpus
piece.json), {"downbeats": [d0, ...]} (bar starts in s, like `l2d beats`), or a plain list
of boundaries. Same --seed -> identical OUT.json and OUT.bvh.

The motion is beat-accented by default (--beat-accent): within each beat it slows on
the beat and speeds up mid-beat, so its kinematic beats (speed minima) fall on the
music beats; --beat-accent 0 gives the paper's generation unchanged.

The bars are tracked in the model's meter; a model trained in several meters (e.g. 3/4
and 4/4) estimates the music's meter among them and dances each bar with the figures
learned in that meter.
"""


def register(sub: argparse._SubParsersAction) -> None:
    from learn2dance.offline.synthesis.synth import MODES
    from learn2dance.realtime.cli.live import add_beat_accent_option

    p = add_command(
        sub,
        "synth",
        help="choreograph + animate a piece of music (writes OUT.json, OUT.bvh)",
        description=HELP,
    )
    p.add_argument("model_dir", metavar="MODEL_DIR", help="model directory from `l2d train`")
    p.add_argument("audio", metavar="AUDIO", help="music file (wav, flac, ogg, mp3)")
    p.add_argument(
        "--mode",
        choices=list(MODES),
        default=DEFAULT_MODE,
        help="figure decoder: best = single best path (paper eq. 12-16), likely = sampled "
        "likely paths (eq. 17-19), exchangeable = with the exchangeable-figures model, "
        f"acoustic = music models only, figure = transition model only (default: {DEFAULT_MODE})",
    )
    p.add_argument("--bars", metavar="FILE", help="bar times as JSON instead of tracking")
    p.add_argument(
        "--seed", type=seed_type, default=0, help=f"random seed, 0..{SEED_MAX} (default 0)"
    )
    p.add_argument(
        "--fps",
        type=finite_float(0.0, min_open=True),
        default=30.0,
        help="output frames per second, > 0 (default 30)",
    )
    p.add_argument(
        "-K",
        dest="K",
        type=int_range(min=1),
        default=4,
        help="oversampling factor of the figure-model sampling, >= 1 (paper IV-B; default 4)",
    )
    p.add_argument(
        "--variation",
        type=finite_float(min=0.0),
        default=1.0,
        help="scale of the HMM-sampled variation around each figure's mean trajectory, "
        ">= 0 (0 = mean trajectories only; default 1)",
    )
    p.add_argument(
        "--smooth",
        type=finite_float(min=0.0),
        default=None,
        help="Gaussian sigma, in model frames, of the low-pass on the sampled variation's "
        "frame-to-frame differences, >= 0 (0 = the paper's white differences; default 4)",
    )
    add_beat_accent_option(p)
    p.add_argument(
        "--delta",
        type=int_range(min=0),
        default=None,
        help="half-width in model frames of the cubic smoothing at figure boundaries, >= 0 "
        "(0 = none; default: 0.2 s worth)",
    )
    p.add_argument(
        "--no-model-tempo",
        dest="model_tempo",
        action="store_false",
        help="track bars with the tracker's generic tempo prior (110 BPM, 0.8 octave) "
        "instead of one centred on the tempo the model was trained at (default)",
    )
    p.add_argument(
        "--no-ground",
        dest="ground",
        action="store_false",
        help="leave the root height and the feet as generated (default: ground the dancer "
        "on the floor and lock planted feet, as the live engine does)",
    )
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="output path stem")
    p.add_argument(
        "--video",
        metavar="OUT.mp4",
        help="also render the dance with the music to a video (headless EGL, 640x360)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.offline.synthesis.synth import synth

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    s = synth(
        args.model_dir,
        args.audio,
        args.out,
        mode=args.mode,
        bars_file=args.bars,
        seed=args.seed,
        fps=args.fps,
        video=args.video,
        progress=say,
        model_tempo=args.model_tempo,
        ground=args.ground,
        K=args.K,
        variation=args.variation,
        delta=args.delta,
        accent=args.beat_accent,
        **({} if args.smooth is None else {"smooth": args.smooth}),
    )
    labels = [b["label"] for b in s["bars"]]
    print(
        f"{len(labels)} bars, {len(set(labels))} distinct figures, {s['n_frames']} frames at "
        f"{s['fps']:g} fps -> {s['bvh']} and {s['bvh'][:-4]}.json"
    )
    return 0
