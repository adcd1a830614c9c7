"""``l2d train CORPUS -o MODEL_DIR``: train the choreography models and write a model dir."""

from __future__ import annotations

import argparse
import sys
import time

from learn2dance.realtime.cli.args import add_command

HELP = """\
Train the Learn2Dance models on a corpus (docs/corpus-format.md) and write a model
directory (model.json + .npz arrays, no pickle; docs/choreography.md):

  H^m  musical measure models: one left-to-right GMM-HMM per bar unit (a figure of n
       bars has n bar units "LABEL#k/n") on the CSCC features of its bars;
  X    exchangeable figure groups: per-piece DTW + spectral clustering of the bars;
  F    figure transition model: an n-gram over bar units plus a start distribution
       (unseen transitions are impossible unless --smoothing > 0);
  H^d  dance figure (motion) models, when learn2dance.offline.training.figure_models is
       installed and the corpus has motion (--no-figure-models skips them).

The corpus is validated first as `l2d corpus check` does (every JSON field, motion
arrays, NaN, audio length): the first problem stops the command (exit 1) with a message
naming the file and field, before any training. A model whose arrays came out NaN or
infinite is never written. Pieces without audio inform F and the label set only.
Progress goes to stderr.
"""


def _pos_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _nonneg(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {v}")
    return v


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``l2d train`` and ``l2d eval`` (model settings)."""
    from learn2dance.realtime.cli.args import seed_type

    g = p.add_argument_group("model settings")
    g.add_argument(
        "--seed", type=seed_type, default=0, help="random seed of every training step (default 0)"
    )
    _add_measure_model_options(g)
    _add_transition_options(g)
    _add_exchangeable_options(g)
    _add_feature_options(g)


def _add_measure_model_options(g: argparse._ArgumentGroup) -> None:
    """H^m: the measure models' HMM size and training."""
    g.add_argument(
        "--states",
        type=_pos_int,
        default=4,
        metavar="S",
        help="HMM states per measure model (default 4)",
    )
    g.add_argument(
        "--mix",
        type=_pos_int,
        default=2,
        metavar="M",
        help="Gaussian mixtures per state (default 2; fewer for units with little data)",
    )
    g.add_argument(
        "--iter",
        type=_pos_int,
        default=8,
        metavar="N",
        help="max Baum-Welch iterations (default 8)",
    )


def _add_transition_options(g: argparse._ArgumentGroup) -> None:
    """F: the figure n-gram and its pseudo-counts."""
    g.add_argument(
        "--ngram",
        type=int,
        default=2,
        metavar="N",
        help="order of the figure n-gram (default 2: the paper's bigram; N > 2 is decoded "
        "through its expanded history states everywhere: synth, eval, live)",
    )
    g.add_argument(
        "--smoothing",
        type=_nonneg,
        default=0.0,
        metavar="ALPHA",
        help="add-ALPHA pseudo-counts to every transition (default 0: unseen transitions impossible)",
    )
    g.add_argument(
        "--start-alpha",
        type=_nonneg,
        default=1.0,
        metavar="ALPHA",
        help="pseudo-counts for every figure start in the start distribution (default 1)",
    )


def _add_exchangeable_options(g: argparse._ArgumentGroup) -> None:
    """X: the exchangeable model's affinity and clustering."""
    g.add_argument(
        "--affinity-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="exchangeable model affinity y = exp(-s / S), s the DTW score (default 1, the paper)",
    )
    g.add_argument(
        "--k-max",
        type=_pos_int,
        default=12,
        metavar="K",
        help="largest number of clusters tried per piece (default 12; chosen by silhouette)",
    )


def _add_feature_options(g: argparse._ArgumentGroup) -> None:
    """The CSCC features' sample rate, hop and window."""
    g.add_argument(
        "--sample-rate",
        type=int,
        default=22050,
        metavar="HZ",
        help="feature sample rate in Hz, >= 16800 (default 22050)",
    )
    g.add_argument(
        "--hop",
        type=_pos_int,
        default=512,
        metavar="SAMPLES",
        help="feature hop in samples (default 512 = 23.2 ms at 22050 Hz)",
    )
    g.add_argument(
        "--win",
        type=_pos_int,
        default=2048,
        metavar="SAMPLES",
        help="feature window in samples (default 2048 = 92.9 ms at 22050 Hz; FFT 2x)",
    )


def settings_from_args(args: argparse.Namespace):  # noqa: ANN201 - TrainSettings
    from learn2dance.offline.training.measure_models import MeasureModelSettings
    from learn2dance.offline.training.train import TrainSettings
    from learn2dance.realtime.choreography.cscc import FeatureSettings
    from learn2dance.realtime.errors import ParameterError

    if args.ngram < 2:
        raise ParameterError(f"--ngram must be >= 2, got {args.ngram}")
    if not args.affinity_scale > 0:
        raise ParameterError(f"--affinity-scale must be > 0, got {args.affinity_scale}")
    fs = FeatureSettings(
        sample_rate=args.sample_rate, win_length=args.win, n_fft=2 * args.win, hop_length=args.hop
    )
    ms = MeasureModelSettings(n_states=args.states, n_mix=args.mix, n_iter=args.iter)
    return TrainSettings(
        features=fs,
        measure=ms,
        ngram_order=args.ngram,
        smoothing=args.smoothing,
        start_alpha=args.start_alpha,
        affinity_scale=args.affinity_scale,
        k_max=args.k_max,
        seed=args.seed,
    )


def stderr_progress(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "train",
        help="train the choreography (and motion) models on a corpus",
        description=HELP,
    )
    p.add_argument("corpus", metavar="CORPUS", help="corpus directory (with corpus.json)")
    p.add_argument(
        "-o", "--out", required=True, metavar="MODEL_DIR", help="model directory to write"
    )
    p.add_argument(
        "--no-figure-models", action="store_true", help="do not train the motion models H^d"
    )
    add_model_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.realtime.extras import TRAINING_MODULES, require_extra

    require_extra("train", *TRAINING_MODULES)
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.training.train import train
    from learn2dance.realtime.cli.args import check_output_args

    check_output_args(args, out="dir")
    settings = settings_from_args(args)
    t0 = time.perf_counter()
    # the validation `l2d corpus check` does (motion arrays, NaN, audio headers vs
    # duration_s): a broken corpus fails here, naming file and field, before any training
    corpus = load_corpus(args.corpus, deep=True)
    out = train(
        corpus,
        args.out,
        settings,
        figure_models=not args.no_figure_models,
        progress=stderr_progress,
    )
    print(f"wrote model {out} ({time.perf_counter() - t0:.1f} s)")
    return 0
