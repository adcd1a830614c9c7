"""``l2d beats``: track beats and bars in an audio file (online, as live, or offline)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from learn2dance.realtime.cli.args import add_command

if TYPE_CHECKING:
    import numpy as np

HELP = """\
Track beats, downbeats, tempo and meter in an audio file and write them as JSON:
{"tempo_bpm": float, "meter": int, "meter_changes": [[s, meter]...], "beats": [s...],
 "downbeats": [s...], "positions": [1..meter per beat], "latency_ms": {...},
 "mode": "online"|"offline", "activation": "hybrid"|"network"|"learned"|"flux"|NPZ}.
Times are seconds of audio from the start of the file. "tempo_bpm" is 60 / the median
beat interval; "meter" is the meter most beats were reported in (online, the tracker
revises it as it goes: "meter_changes" lists each change, the first at the first beat;
"tempo_bpm_final" is the tracker's last tempo estimate).

--online (default) feeds the causal tracker block by block exactly as the live engine
does (latency_ms gives the declared analysis latency and the measured report latency
reported_s - time_s per beat: median, p95, max). --offline decodes the whole file with
look-ahead (Viterbi), for corpus import and comparison; for the beats of a recording
(not a live stream) it is the more accurate mode (ballroom local F 0.905 vs 0.881 online
and 0.853 librosa; 30 s excerpts 0.884 vs 0.828 / 0.818; docs/beats.md).

--activation: online, the default is hybrid: the classic tracker (the learned activation,
a small MLP on the band flux) with the beat network's downbeat evidence in its bar filter
(realtime/beats/beat_network.npz). learned, flux (hand-made) or a weights .npz select the
classic tracker without the network, network the network tracker (a GRU's beat /
downbeat probabilities and a bar-pointer filter). The offline mode is the classic one
(flux by default; learned or a .npz also work).

The tempo prior is generic (network: 120 BPM, 0.5 octave; hybrid and classic: 110 BPM,
0.8 octave) unless --tempo BPM[:OCTAVES] centres it elsewhere, or --model MODEL_DIR takes
the meter and the training tempo of a dance
model, exactly as `l2d live` / `l2d synth` track with that model (use it to check what
the live engine will hear).
"""


def _meter(s: str) -> int | None:
    if s == "auto":
        return None
    try:
        m = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--meter must be auto, 2, 3 or 4, got {s!r}") from None
    if m not in (2, 3, 4):
        raise argparse.ArgumentTypeError(f"--meter must be auto, 2, 3 or 4, got {m}")
    return m


def _tempo(s: str) -> tuple[float, float]:
    bpm_s, _, oct_s = s.partition(":")
    try:
        bpm = float(bpm_s)
        octv = float(oct_s) if oct_s else 0.3
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--tempo must be BPM or BPM:OCTAVES (e.g. 87 or 87:0.3), got {s!r}"
        ) from None
    if not (55.0 <= bpm <= 215.0 and 0.0 < octv <= 2.0):
        raise argparse.ArgumentTypeError(
            f"--tempo needs 55 <= BPM <= 215 and 0 < OCTAVES <= 2, got {bpm}:{octv}"
        )
    return bpm, octv


def _block(s: str) -> int:
    try:
        n = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--block must be an integer, got {s!r}") from None
    if not 64 <= n <= 4096:
        raise argparse.ArgumentTypeError(f"--block must be 64..4096 samples, got {n}")
    return n


def reported_meter(meters: list[int], default: int) -> int:
    """The meter most beats were reported in (ties: the later one to be reported);
    ``default`` (the tracker's estimate) without beats."""
    if not meters:
        return int(default)
    counts = Counter(meters)
    last_seen = {m: i for i, m in enumerate(meters)}
    return int(max(counts, key=lambda m: (counts[m], last_seen[m])))


def meter_changes(times: list[float], meters: list[int]) -> list[list[float | int]]:
    """``[[time_s, meter], ...]``: the first beat's meter, then each beat where the
    reported meter changed."""
    out: list[list[float | int]] = []
    for t, m in zip(times, meters, strict=True):
        if not out or out[-1][1] != m:
            out.append([round(float(t), 4), int(m)])
    return out


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "beats",
        help="track beats / bars / tempo of an audio file (online or offline), write JSON",
        description=HELP,
    )
    p.add_argument("audio", metavar="AUDIO", help="audio file (wav, flac, ogg, mp3)")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--online",
        dest="mode",
        action="store_const",
        const="online",
        help="causal tracker fed block by block, as live (default)",
    )
    g.add_argument(
        "--offline",
        dest="mode",
        action="store_const",
        const="offline",
        help="whole-file decoding with look-ahead",
    )
    p.set_defaults(mode="online")
    p.add_argument(
        "--meter",
        type=_meter,
        default=None,
        metavar="auto|N",
        help="beats per bar: auto (estimate among 2, 3, 4; default) or 2, 3, 4",
    )
    p.add_argument(
        "--block",
        type=_block,
        default=512,
        metavar="N",
        help="online block size in samples, 64..4096 (default 512)",
    )
    t = p.add_mutually_exclusive_group()
    t.add_argument(
        "--tempo",
        type=_tempo,
        default=None,
        metavar="BPM[:OCT]",
        help="centre the tempo prior on BPM, standard deviation OCT octaves (default 0.3)",
    )
    t.add_argument(
        "--model",
        metavar="MODEL_DIR",
        help="track as `l2d live` does with this model: its meter (unless --meter is "
        "given) and the tempo it was trained at",
    )
    p.add_argument(
        "--activation",
        default=None,
        metavar="hybrid|network|learned|flux|NPZ",
        help="online: hybrid (the classic tracker's beats, the beat network's downbeat "
        "evidence in its bar filter), network (the network + bar-pointer tracker, "
        "realtime/beats/neural.py), or the classic tracker with the activation learned (a small MLP on the band flux), "
        "flux (the hand-made broadband flux) or a weights .npz from "
        "python -m learn2dance.offline.training.beat_activation; the default is "
        "realtime/beats/factory.py's DEFAULT_ACTIVATION. Offline: learned, flux (default) or NPZ",
    )
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION, ONLINE_ONLY
    from learn2dance.realtime.errors import L2DError
    from learn2dance.realtime.paths import check_output_path

    check_output_path(args.json, kind="file", option="--json")
    kw, meter = tracker_settings(args)
    activation = args.activation or ("flux" if args.mode == "offline" else DEFAULT_ACTIVATION)
    if args.mode == "offline" and activation in ONLINE_ONLY:
        raise L2DError(
            f"l2d beats: --activation {activation} is online only (the offline mode "
            "takes learned, flux or a weights .npz)"
        )
    y, sr = load_audio(args.audio, mono=False)
    y, sr = tracker_input(y, sr, args.audio)
    dur = y.shape[0] / sr
    t0 = time.perf_counter()
    if args.mode == "offline":
        out = beats_offline(y, sr, meter=meter, activation=activation, prior=kw)
    else:
        out = beats_online(y, sr, meter=meter, activation=activation, prior=kw, block=args.block)
    el = time.perf_counter() - t0
    out["activation"] = activation
    try:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    except OSError as e:
        raise L2DError(f"--json {args.json}: cannot write ({e})") from e
    print(
        f"l2d beats: {args.audio}: {len(out['beats'])} beats, {out['tempo_bpm']:.1f} BPM, "
        f"meter {out['meter']} ({args.mode}, {el:.1f} s for {dur:.1f} s of audio) -> {args.json}",
        file=sys.stderr,
    )
    return 0


def tracker_input(y: np.ndarray, sr: int, name: str) -> tuple[np.ndarray, int]:
    """(audio, rate) for the tracker: resampled to :func:`tracker_rate` when the file's
    rate is outside the tracker's range (e.g. 96 kHz -> 44.1 kHz); refused (AudioError)
    when it holds no music (silence, DC, noise)."""
    import numpy as np

    from learn2dance.realtime.audio.content import check_music
    from learn2dance.realtime.audio.resample import resample, tracker_rate

    rate = tracker_rate(sr)
    if rate != sr:
        print(f"l2d beats: {name}: {sr} Hz resampled to {rate} Hz for the tracker", file=sys.stderr)
        y = resample(y.T, sr, rate).T
    check_music(y, rate, name)
    return np.ascontiguousarray(y, dtype=np.float32), rate


def tracker_settings(args: argparse.Namespace) -> tuple[dict, int | None]:
    """(tempo prior keywords of the tracker, meter or None = estimate) from --tempo, or
    --model (its training tempo and meter, as `l2d live` tracks), and --meter."""
    from learn2dance.realtime.beats.tracker import tempo_prior_kwargs

    kw: dict = {}
    meter = args.meter
    if args.tempo is not None:
        kw = tempo_prior_kwargs(args.tempo)
    elif args.model:
        from learn2dance.realtime.choreography.model import DanceModel

        lm = DanceModel.load(args.model)
        kw = lm.tracker_kwargs()
        if meter is None and lm.meter in (2, 3, 4):
            meter = lm.meter
        elif meter is None:
            print(
                f"l2d beats: {args.model}: the model's meter ({lm.meter} beats per bar) is not "
                "one the tracker follows (2, 3, 4): estimating the meter",
                file=sys.stderr,
            )
        if not kw:
            print(
                f"l2d beats: {args.model} records no training tempo (trained before it was "
                "stored): generic tempo prior",
                file=sys.stderr,
            )
    return kw, meter


def beats_offline(
    y: np.ndarray, sr: int, *, meter: int | None, activation: str, prior: dict
) -> dict:
    """The JSON of --offline: whole-file decoding with look-ahead."""
    from learn2dance.realtime.beats.offline import track_offline

    res = track_offline(y, sr, meter=meter, activation=activation, **prior)
    out = {
        "mode": "offline",
        "tempo_bpm": float(res.tempo_bpm),
        "meter": int(res.meter),
        "beats": [round(float(t), 4) for t in res.beats],
        "downbeats": [round(float(t), 4) for t in res.downbeats],
        "positions": [int(p) for p in res.positions],
        "meter_changes": meter_changes(list(res.beats[:1]), [int(res.meter)] * len(res.beats[:1])),
        "latency_ms": {"declared": None, "note": "offline: whole file, look-ahead"},
    }
    out["tempo_prior"] = prior or None
    return out


def beats_online(
    y: np.ndarray, sr: int, *, meter: int | None, activation: str, prior: dict, block: int
) -> dict:
    """The JSON of --online: the causal tracker fed ``block`` samples at a time (a
    progress line on stderr every 2 s)."""
    import numpy as np

    from learn2dance.realtime.beats.factory import make_live_tracker

    bt = make_live_tracker(
        sr,
        meter=meter,
        channels=1 if y.ndim == 1 else y.shape[1],
        activation=activation,
        **prior,
    )
    dur = y.shape[0] / sr
    ev = []
    meters: list[int] = []  # the tracker's meter when each beat was reported
    next_report = time.perf_counter() + 2.0
    for i in range(0, y.shape[0], block):
        new = bt.process(y[i : i + block])
        ev += new
        meters += [int(bt.meter)] * len(new)
        if time.perf_counter() > next_report:
            print(f"l2d beats: {i / sr:6.1f} / {dur:.1f} s, {len(ev)} beats", file=sys.stderr)
            next_report += 2.0
    lat = np.array([1e3 * (e.reported_s - e.time_s) for e in ev]) if ev else np.zeros(0)
    ibis = np.diff([e.time_s for e in ev])
    # the median interval of the emitted beats (as offline); with fewer than two
    # beats, the tracker's own tempo estimate (the last beat's)
    final = float(ev[-1].tempo_bpm) if ev else (float(bt.tempo_bpm or 0.0))
    tempo = 60.0 / float(np.median(ibis)) if ibis.size else final
    return {
        "mode": "online",
        "tempo_bpm": float(tempo),
        "tempo_bpm_final": final,
        "meter": reported_meter(meters, int(bt.meter)),
        "meter_changes": meter_changes([e.time_s for e in ev], meters),
        "beats": [round(e.time_s, 4) for e in ev],
        "downbeats": [round(e.time_s, 4) for e in ev if e.position == 1],
        "positions": [int(e.position) for e in ev],
        "confidence": [round(e.confidence, 3) for e in ev],
        "latency_ms": {
            "declared": 1e3 * bt.latency_s,
            "block_ms": 1e3 * block / sr,
            "median": float(np.median(lat)) if lat.size else None,
            "p95": float(np.percentile(lat, 95)) if lat.size else None,
            "max": float(lat.max()) if lat.size else None,
        },
        "tempo_prior": prior or None,
    }
