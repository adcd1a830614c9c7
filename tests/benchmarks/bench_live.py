"""Live-engine speed on real music: ``l2d live --speed 0 --headless --stats`` per file.

Files: ``../shared/data/music_cc/*.ogg`` and the ballroom songs (``music/{W,C,R}/*.mp3``;
``--per-dance N`` of each, default all). Rendering is off (no window, no sinks); the pose
stream (figure HMMs at 60 Hz) runs. Targets (issue 7): realtime_factor <= 0.02, block
p99 <= 2 ms, a bar decision <= 5 ms for 32 figures (``bar_decision_ms``: the bar's last
CSCC frames + emission scores of all figures + online decoding + commit).

    python -m tests.benchmarks.bench_live MODEL_DIR [--per-dance N] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


def files(per_dance: int | None) -> list[Path]:
    out = sorted((DATA / "music_cc").glob("*.ogg"))
    for d in ("W", "C", "R"):
        fs = sorted((DATA / "ballroom" / "music" / d).glob("*.mp3"), key=lambda p: int(p.stem))
        out += fs[:per_dance] if per_dance else fs
    return out


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("model")
    ap.add_argument(
        "--per-dance", type=int, default=None, help="ballroom songs per dance (default all)"
    )
    ap.add_argument("--block", type=int, default=512)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}; skipping", file=sys.stderr)
        return 0
    l2d = [sys.executable, "-m", "learn2dance.realtime.cli.main"]
    rows = []
    import json as _j

    n_fig = len(_j.loads((Path(args.model) / "model.json").read_text())["labels"])
    print(f"model {args.model}: {n_fig} figures (bar units)", flush=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as td:
        for f in files(args.per_dance):
            st_path = Path(td) / "s.json"
            cmd = l2d + [
                "live",
                args.model,
                "--input",
                str(f),
                "--speed",
                "0",
                "--headless",
                "--quiet",
                "--block",
                str(args.block),
                "--stats",
                str(st_path),
            ]
            r = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if r.returncode != 0:
                print(f"{f.name}: FAILED {r.stderr[-500:]}", file=sys.stderr)
                rows.append({"file": str(f), "error": r.stderr[-500:]})
                continue
            st = json.loads(st_path.read_text())
            row = {
                "file": f"{f.parent.name}/{f.name}",
                "audio_s": round(st["audio_seconds"], 1),
                "rtf": st["realtime_factor"],
                "cpu_rtf": st["cpu_realtime_factor"],
                "block_ms": st["block_ms"],
                "block_cpu_ms": st["block_cpu_ms"],
                "bar_decision_cpu_ms": st["bar_decision_cpu_ms"],
                "load_1min": st["load_average_1min"],
                "bar_decision_ms": st["bar_decision_ms"],
                "pose_generation_ms": st["pose_generation_ms"],
                "bars": st["bars"],
                "hold_bars": st["hold_bars"],
                "beats": st["beats"],
                "pose_frames": st["pose_frames"],
            }
            rows.append(row)
            print(
                f"{row['file'][:40]:40s} {row['audio_s']:6.1f} s  rtf {row['rtf']:.4f} (cpu "
                f"{row['cpu_rtf']:.4f})  block cpu p99 {row['block_cpu_ms']['p99']:.3f}  bar cpu "
                f"p99 {row['bar_decision_cpu_ms']['p99']:.2f}  load {row['load_1min']:.1f}  block "
                f"p50 {row['block_ms']['p50']:.3f} p99 {row['block_ms']['p99']:.3f} max "
                f"{row['block_ms']['max']:.2f} ms  bar p50 {row['bar_decision_ms']['p50']:.2f} "
                f"p99 {row['bar_decision_ms']['p99']:.2f} ms  posegen p50 "
                f"{row['pose_generation_ms']['p50']:.2f} ms  bars {row['bars']}",
                flush=True,
            )
    ok = [r for r in rows if "error" not in r]
    audio = sum(r["audio_s"] for r in ok)
    summ = {
        "model_figures": n_fig,
        "files": len(ok),
        "failed": len(rows) - len(ok),
        "audio_s": round(audio, 1),
        "rtf_overall": sum(r["rtf"] * r["audio_s"] for r in ok) / max(audio, 1e-9),
        "rtf_max": max(r["rtf"] for r in ok),
        "cpu_rtf_overall": sum(r["cpu_rtf"] * r["audio_s"] for r in ok) / max(audio, 1e-9),
        "block_cpu_p99_ms_median": float(np.median([r["block_cpu_ms"]["p99"] for r in ok])),
        "block_cpu_p99_ms_max": max(r["block_cpu_ms"]["p99"] for r in ok),
        "bar_decision_cpu_p50_ms_median": float(
            np.median([r["bar_decision_cpu_ms"]["p50"] for r in ok])
        ),
        "bar_decision_cpu_p99_ms_max": max(r["bar_decision_cpu_ms"]["p99"] for r in ok),
        "block_p99_ms_median": float(np.median([r["block_ms"]["p99"] for r in ok])),
        "block_p99_ms_max": max(r["block_ms"]["p99"] for r in ok),
        "bar_decision_p50_ms_median": float(np.median([r["bar_decision_ms"]["p50"] for r in ok])),
        "bar_decision_p99_ms_max": max(r["bar_decision_ms"]["p99"] for r in ok),
        "pose_generation_p50_ms_median": float(
            np.median([r["pose_generation_ms"]["p50"] for r in ok])
        ),
        "load_average": os.getloadavg(),
    }
    print(json.dumps(summ, indent=1))
    if args.json:
        from tests.benchmarks.record import figure, write

        s = summ
        figs = [
            figure(f"files ({s['audio_s']} s of audio), failed", f"{s['files']}, {s['failed']}"),
            figure("model bar units", s["model_figures"]),
            figure("real-time factor (wall / audio), overall", s["rtf_overall"], readme=True),
            figure("real-time factor, worst file", s["rtf_max"]),
            figure("block p99, median over files", s["block_p99_ms_median"], "ms"),
            figure("block p99, worst file", s["block_p99_ms_max"], "ms"),
            figure("bar decision p50, median over files", s["bar_decision_p50_ms_median"], "ms"),
            figure("bar decision p99, worst file", s["bar_decision_p99_ms_max"], "ms"),
            figure("pose generation of a bar p50", s["pose_generation_p50_ms_median"], "ms"),
            figure("block thread-CPU p99, worst file", s["block_cpu_p99_ms_max"], "ms"),
        ]
        details = {"summary": summ, "files": rows}
        write(args.json, "tests.benchmarks.bench_live", "Live engine speed", figs, details)
    return 0


if __name__ == "__main__":
    sys.exit(main())
