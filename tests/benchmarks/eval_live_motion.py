"""Beat alignment of the *live* engine's motion (issue 5 / 7): BAS of the pose stream.

For each song, the first ``--seconds`` of audio are replayed through the live engine
(``Engine.run``, ``--speed 0``, the pose stream at ``--fps``) once per beat-accent value;
the frames are put through forward kinematics and their kinematic beats (AIST++: local
minima of the mean joint speed) are scored with the Beat Alignment Score against

- the beats the engine itself tracked (``own``): what the avatar is locked to, and
- the offline tracker's beats of the same audio (``offline``, the model's meter and
  tempo prior, as ``l2d synth`` tracks them): an independent reference.

Smoothness of the same frames: the speed of the fastest joint per frame (p99, max, and
frames above 6 m/s, i.e. 10 cm per frame at 60 fps), after ``--skip``.

Kinematic beats before ``--skip`` seconds (the hold bar before beat lock) are ignored.

    python -m tests.benchmarks.eval_live_motion MODEL_DIR SONG [SONG ...] [--seconds 60]
        [--accents 0 0.2] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from learn2dance.realtime.engine.sinks import Sink  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("model")
    ap.add_argument("songs", nargs="+")
    ap.add_argument("--seconds", type=float, default=60.0, help="audio per song (default 60)")
    ap.add_argument("--skip", type=float, default=4.0, help="ignore the first S s (default 4)")
    ap.add_argument("--fps", type=float, default=30.0, help="pose rate (default 30)")
    ap.add_argument("--accents", type=float, nargs="+", default=[0.0, 0.2])
    ap.add_argument("--json")
    return ap.parse_args(argv)


class Capture(Sink):
    """Keeps the pose stream and the engine's beat times."""

    def __init__(self) -> None:
        self.root: list[np.ndarray] = []
        self.ang: list[np.ndarray] = []
        self.beats: list[float] = []

    def on_frame(self, f) -> None:  # noqa: ANN001
        self.root.append(np.array(f.root_pos))
        self.ang.append(np.array(f.angles))

    def on_beat(self, b) -> None:  # noqa: ANN001
        self.beats.append(float(b.t))


def accent_run(
    a: argparse.Namespace, model, y: np.ndarray, sr: int, acc: float, off: np.ndarray
) -> dict:
    """Replay ``y`` through the engine with beat accent ``acc``; BAS and joint speeds."""
    from learn2dance.offline.evaluation.motion_metrics import beat_alignment_score, kinematic_beats
    from learn2dance.realtime.audio.sources import ArraySource
    from learn2dance.realtime.engine.engine import Engine, EngineConfig
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    cap = Capture()
    eng = Engine(model, [cap], EngineConfig(fps=a.fps, beat_accent=acc))
    eng.run(ArraySource(y, sr, block_size=512, speed=0))
    pos, _ = forward_kinematics(model.figure_models.skeleton, np.array(cap.root), np.array(cap.ang))
    kb = kinematic_beats(pos, a.fps)
    kb = kb[(kb > a.skip) & (kb < y.size / sr - 1.0)]
    own = np.array(cap.beats)
    # smoothness: speed of the fastest joint per frame (m/s), after the hold bar
    t_fr = np.arange(pos.shape[0]) / a.fps
    sp = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1) * a.fps / 100.0
    sp = sp[t_fr[1:] > a.skip]
    return {
        "kinematic_beats": int(kb.size),
        "own_beats": int(own.size),
        "bas_own": beat_alignment_score(kb, own),
        "bas_offline": beat_alignment_score(kb, off),
        "speed_p99_ms": float(np.percentile(sp, 99)) if sp.size else None,
        "speed_max_ms": float(sp.max()) if sp.size else None,
        "frames_over_6ms": int(np.sum(sp > 6.0)),
    }


def song_row(a: argparse.Namespace, model, song: str) -> dict:
    """One song: its offline beats and one :func:`accent_run` per ``--accents`` value."""
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.beats.offline import track_offline

    y, sr = load_audio(song, sr=model.sample_rate)
    y = y[: int(a.seconds * sr)]
    meter = model.meter if model.meter in (2, 3, 4) else None
    off = np.asarray(track_offline(y, sr, meter=meter, **model.tracker_kwargs(True)).beats)
    row = {"song": song, "seconds": y.size / sr, "offline_beats": int(off.size)}
    for acc in a.accents:
        row[f"accent_{acc:g}"] = accent_run(a, model, y, sr, acc, off)
    return row


def print_song(row: dict, accents: list[float]) -> None:
    parts = [
        f"A={acc:g}: own {r['bas_own']:.3f} offline {r['bas_offline']:.3f} "
        f"speed p99 {r['speed_p99_ms']:.2f} max {r['speed_max_ms']:.2f} m/s "
        f"> 6 m/s {r['frames_over_6ms']}"
        for acc, r in ((x, row[f"accent_{x:g}"]) for x in accents)
    ]
    name = os.path.join(*row["song"].replace(os.sep, "/").split("/")[-2:])
    print(f"{name[-36:]:36s} " + " | ".join(parts), flush=True)


def print_means(rows: list[dict], accents: list[float]) -> None:
    for acc in accents:
        k = f"accent_{acc:g}"
        print(
            f"mean A={acc:g}: BAS vs own beats {np.nanmean([r[k]['bas_own'] for r in rows]):.3f}, "
            f"vs offline beats {np.nanmean([r[k]['bas_offline'] for r in rows]):.3f}; "
            f"fastest joint p99 {np.nanmean([r[k]['speed_p99_ms'] for r in rows]):.2f} m/s, "
            f"max {np.nanmean([r[k]['speed_max_ms'] for r in rows]):.2f} m/s, "
            f"frames > 6 m/s {np.mean([r[k]['frames_over_6ms'] for r in rows]):.1f} per song"
        )


def write_record(a: argparse.Namespace, rows: list[dict]) -> None:
    from tests.benchmarks.record import figure, write

    figs = []
    for acc in a.accents:
        k = f"accent_{acc:g}"
        for b in ("own", "offline"):
            v = float(np.nanmean([r[k][f"bas_{b}"] for r in rows]))
            figs.append(figure(f"BAS vs {b} beats, beat accent {acc:g}", v, digits=3))
    details = {"model": a.model, "args": vars(a), "songs": rows}
    title = f"Live motion on the beat ({len(rows)} songs)"
    write(a.json, "tests.benchmarks.eval_live_motion", title, figs, details)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)

    from learn2dance.realtime.choreography.model import DanceModel

    model = DanceModel.load(a.model)
    rows = []
    for song in a.songs:
        rows.append(song_row(a, model, song))
        print_song(rows[-1], a.accents)
    print_means(rows, a.accents)
    if a.json:
        write_record(a, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
