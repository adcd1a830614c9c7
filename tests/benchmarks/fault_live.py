"""Fault injection through the real live engine (tracker, decoder, figure stream).

Real music (default: the CC-BY waltz of ``../shared/data/music_cc``, looped to 80 s) with
injected faults, replayed at ``--speed 0`` (or 1, to check the wall-clock frame rate):

- 2 s of digital silence at 15 s;
- NaN bursts (5 x 40 ms, one every 0.5 s) at 25 s, and +inf / clipping (x 8) at 28 s;
- a +15 % tempo jump at 40 s (the rest of the audio time-compressed by 1/1.15);
- a 3 s dropout (zeros) at 55 s.

Checks: pose frames keep flowing at the set rate (audio-time stamps exactly 1/fps apart,
none missing; with ``--speed 1`` also the wall-clock rate), and the figure stream resumes
after each fault (time from the fault's end to the next decoded figure). Writes a JSON.

    python -m tests.benchmarks.fault_live MODEL_DIR [--audio FILE] [--speed 0] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from learn2dance.realtime.audio.files import load_audio
from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.engine.sinks import Sink

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


class FrameLog(Sink):
    name = "framelog"

    def __init__(self) -> None:
        self.t: list[float] = []
        self.wall: list[float] = []
        self.idx: list[int] = []

    def on_frame(self, f) -> None:  # noqa: ANN001
        self.t.append(f.t)
        self.idx.append(f.index)
        self.wall.append(time.perf_counter())


def build(y: np.ndarray, sr: int, seconds: float) -> tuple[np.ndarray, dict]:
    import librosa

    n = int(seconds * sr)
    y = np.resize(y, n).astype(np.float32)  # loop
    faults = {}
    a = int(40 * sr)
    fast = librosa.effects.time_stretch(y[a:], rate=1.15).astype(np.float32)
    y = np.concatenate([y[:a], fast])[:n]
    if y.size < n:
        y = np.concatenate([y, np.resize(fast, n - y.size)])
    faults["tempo_jump_+15%"] = (40.0, 40.0)
    y[int(15 * sr) : int(17 * sr)] = 0.0
    faults["silence_2s"] = (15.0, 17.0)
    for k in range(5):
        s = int((25 + 0.5 * k) * sr)
        y[s : s + int(0.04 * sr)] = np.nan
    faults["nan_bursts"] = (25.0, 27.04)
    s = int(28 * sr)
    y[s : s + 200] = np.inf
    y[s : s + int(1.0 * sr)] *= 8.0
    faults["inf_and_clipping"] = (28.0, 29.0)
    y[int(55 * sr) : int(58 * sr)] = 0.0
    faults["dropout_3s"] = (55.0, 58.0)
    return y, faults


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("model")
    ap.add_argument("--audio", default=None)
    ap.add_argument("--seconds", type=float, default=80.0)
    ap.add_argument("--speed", type=float, default=0.0)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    model = DanceModel.load(args.model)
    audio = args.audio or next(iter(sorted((DATA / "music_cc").glob("*waltz*.ogg"))), None)
    if audio is None:
        print("no audio (give --audio)", file=sys.stderr)
        return 2
    y, sr = load_audio(audio, sr=model.sample_rate)
    y, faults = build(y, sr, args.seconds)
    log = FrameLog()
    eng = Engine(model, [log], EngineConfig(fps=args.fps))
    st = eng.run(ArraySource(y, sr, block_size=512, speed=args.speed))
    t = np.array(log.t)
    dt = np.diff(t)
    figs = [f for f in st["figures"]]
    starts = np.array([f["t"] for f in figs])
    resume = {}
    for name, (_a, b) in faults.items():
        after = starts[starts >= b]
        resume[name] = None if after.size == 0 else round(float(after[0] - b), 3)
    bars = np.array([f["t"] for f in figs])
    bd = np.diff(bars)
    pre = bd[(bars[:-1] > 30) & (bars[:-1] < 39)]
    post = bd[(bars[:-1] > 45) & (bars[:-1] < 54)]
    ratio = float(np.median(pre) / np.median(post)) if pre.size and post.size else None
    out = {
        "audio": str(audio),
        "seconds": args.seconds,
        "speed": args.speed,
        "fps": args.fps,
        "faults_s": faults,
        "pose_frames": int(t.size),
        "expected_frames": int(np.floor((args.seconds - st["pose_delay_ms"] / 1e3) * args.fps)) + 1,
        "frame_dt_min_s": float(dt.min()),
        "frame_dt_max_s": float(dt.max()),
        "frames_contiguous": bool(np.all(np.diff(log.idx) == 1)),
        "wall_fps": (t.size - 1) / (log.wall[-1] - log.wall[0]) if args.speed > 0 else None,
        "max_wall_gap_ms": float(np.max(np.diff(log.wall)) * 1e3) if args.speed > 0 else None,
        "resume_after_fault_s": resume,
        "bar_period_ratio_before_after_jump": ratio,
        "hold_bars": st["hold_bars"],
        "lost_lock_events": st["lost_lock_events"],
        "relocks": st["relocks"],
        "nonfinite_blocks": st["nonfinite_blocks"],
        "clipped_blocks": st["clipped_blocks"],
        "bars": st["bars"],
        "beats": st["beats"],
        "block_ms": st["block_ms"],
        "realtime_factor": st["realtime_factor"],
    }
    print(json.dumps(out, indent=1))
    if args.json:
        from tests.benchmarks.record import figure, write

        res = [v for v in out["resume_after_fault_s"].values() if v is not None]
        figs = [
            figure("pose frames (expected)", f"{out['pose_frames']} ({out['expected_frames']})"),
            figure("frames contiguous", out["frames_contiguous"]),
            figure("largest gap between pose frames", out["frame_dt_max_s"], "s"),
            figure("figures resume after a fault, earliest", min(res, default=None), "s"),
            figure("figures resume after a fault, latest", max(res, default=None), "s"),
            figure(
                "bar period ratio across the +15 % jump", out["bar_period_ratio_before_after_jump"]
            ),
            figure("hold bars", out["hold_bars"]),
        ]
        write(args.json, "tests.benchmarks.fault_live", "Fault injection", figs, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
