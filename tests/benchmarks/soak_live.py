"""10-minute soak of the live engine at ``--speed 0``: memory must stay flat.

The real music of ``../shared/data/music_cc`` is concatenated and looped to ``--minutes``
of audio and replayed through the full engine (real tracker, decoder, figure stream at
60 Hz, a counting sink). Every 30 s of audio the process RSS (``/proc/self/statm``) and,
with ``--tracemalloc``, the traced Python heap are sampled. Reported: the samples, the
growth between the first sample after warm-up (60 s) and the last, and the slope of a
line fitted to them (MB per minute of audio).

    python -m tests.benchmarks.soak_live MODEL_DIR [--minutes 10] [--tracemalloc] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np

from learn2dance.realtime.audio.files import load_audio
from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.engine.sinks import Sink

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


class Count(Sink):
    name = "count"
    n = 0

    def on_frame(self, f) -> None:  # noqa: ANN001
        self.n += 1


ENGINE_STATS = (
    "audio_seconds",
    "wall_seconds",
    "realtime_factor",
    "blocks",
    "block_ms",
    "bars",
    "beats",
    "hold_bars",
    "pose_frames",
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("model")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--tracemalloc", action="store_true")
    ap.add_argument("--json", default=None)
    return ap.parse_args(argv)


def looped_music(sr: int, minutes: float) -> np.ndarray:
    """The music of ``DATA/music_cc`` concatenated and looped to ``minutes`` (float32)."""
    parts = [load_audio(f, sr=sr)[0] for f in sorted((DATA / "music_cc").glob("*.ogg"))]
    y = np.concatenate(parts)
    return np.resize(y, int(minutes * 60 * sr)).astype(np.float32)


def memory_sampler(sr: int, traced: bool, samples: list[dict]) -> Callable[[Engine], None]:
    """The engine's ``progress`` callback: append a memory sample every 30 s of audio."""
    state = {"next": 0.0}
    t0 = time.perf_counter()

    def progress(e: Engine) -> None:
        t = e.st.audio_samples / sr
        if t >= state["next"]:
            state["next"] += 30.0
            row = {
                "audio_s": round(t, 1),
                "rss_mb": round(rss_mb(), 2),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            if traced:
                row["traced_mb"] = round(tracemalloc.get_traced_memory()[0] / 2**20, 3)
            samples.append(row)
            print(row, file=sys.stderr, flush=True)

    return progress


def summarise(minutes: float, samples: list[dict], st: dict) -> dict:
    """Growth and slope of the samples after the first minute, and the engine's stats."""
    warm = [s for s in samples if s["audio_s"] >= 60.0]
    x = np.array([s["audio_s"] / 60 for s in warm])
    out = {"minutes": minutes, "samples": samples}
    for key in ("rss_mb", "traced_mb"):
        if warm and key in warm[0]:
            v = np.array([s[key] for s in warm])
            out[f"{key}_growth_after_warmup"] = round(float(v[-1] - v[0]), 3)
            out[f"{key}_slope_per_min"] = (
                round(float(np.polyfit(x, v, 1)[0]), 4) if v.size > 1 else 0.0
            )
    out.update({k: st[k] for k in ENGINE_STATS})
    out["figures_logged"] = len(st["figures"])
    return out


def write_record(path: str, minutes: float, samples: list[dict], out: dict) -> None:
    from tests.benchmarks.record import figure, write

    figs = [
        figure(f"{k} after the first minute", out[k], "MB")
        for k in ("rss_mb_growth_after_warmup", "traced_mb_growth_after_warmup")
        if k in out
    ]
    figs += [
        figure("RSS at the end", samples[-1]["rss_mb"], "MB") if samples else None,
        figure("real-time factor", out["realtime_factor"]),
        figure("hold bars", out["hold_bars"]),
    ]
    title = f"Soak: {minutes:g} minutes of live engine"
    write(path, "tests.benchmarks.soak_live", title, [f for f in figs if f], out)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    model = DanceModel.load(args.model)
    sr = model.sample_rate
    y = looped_music(sr, args.minutes)
    sink = Count()
    eng = Engine(model, [sink], EngineConfig())
    if args.tracemalloc:
        tracemalloc.start()
    samples: list[dict] = []
    progress = memory_sampler(sr, args.tracemalloc, samples)
    st = eng.run(ArraySource(y, sr, block_size=512, speed=0), progress=progress)
    out = summarise(args.minutes, samples, st)
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}, indent=1))
    if args.json:
        write_record(args.json, args.minutes, samples, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
