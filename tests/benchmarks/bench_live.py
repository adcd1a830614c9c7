"""Live-engine speed on real music: ``l2d live --speed 0 --headless --stats`` per file,
bare and with the outputs a show uses.

Files: ``../shared/data/music_cc/*.ogg`` and the ballroom songs (``music/{W,C,R}/*.mp3``;
``--per-dance N`` of each, default all). Rendering is off (no window); the pose stream
(figure HMMs at 60 Hz) runs. Two set-ups (``--setups``, default both):

- ``bare``: no sinks;
- ``outputs``: ``--osc`` and ``--vmc`` to loopback receivers (sockets this script
  drains every 10 ms in a thread, counting datagrams and the largest: the engine at
  full speed sends thousands a second, and a wake-up per datagram would put the
  harness's cost on the engine's CPUs) and ``--record OUT.bvh``.

Each file and set-up runs ``--repeats`` times (default 3) and the run with the lowest
real-time factor is kept (best of three). Targets (issues 7 and 21): realtime_factor <=
0.02 and block p99 <= 2 ms, with the outputs too, and a bar decision <= 5 ms for 32
figures (``bar_decision_ms``: the bar's last CSCC frames + emission scores of all
figures + online decoding + commit).

    python -m tests.benchmarks.bench_live MODEL_DIR [--per-dance N] [--repeats 3]
        [--setups bare,outputs] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))
SETUPS = ("bare", "outputs")


def files(per_dance: int | None) -> list[Path]:
    out = sorted((DATA / "music_cc").glob("*.ogg"))
    for d in ("W", "C", "R"):
        fs = sorted((DATA / "ballroom" / "music" / d).glob("*.mp3"), key=lambda p: int(p.stem))
        out += fs[:per_dance] if per_dance else fs
    return out


#: how often the receivers drain their sockets (s)
DRAIN_S = 0.01


class Receiver:
    """A UDP socket on 127.0.0.1 read by a thread: datagrams and the largest, in bytes.

    The thread drains the socket every ``DRAIN_S`` (all queued datagrams, into one
    preallocated buffer; a 4 MB socket buffer holds far more than that much), so the
    harness's own cost per datagram (a wake-up, a new bytes object) stays off the two
    CPUs the engine and its output process run on."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.datagrams = 0
        self.max_bytes = 0
        self._buf = bytearray(65536)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _drain(self) -> None:
        recv_into, buf = self.sock.recv_into, self._buf
        while True:
            try:
                n = recv_into(buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.datagrams += 1
            if n > self.max_bytes:
                self.max_bytes = n

    def _run(self) -> None:
        while not self._stop.wait(DRAIN_S):
            self._drain()
        self._drain()

    def close(self) -> None:
        self._stop.set()
        self.thread.join()
        self.sock.close()


def run_once(l2d: list[str], args, f: Path, setup: str, td: Path, env: dict) -> dict:
    """One ``l2d live`` run of file ``f``: its --stats (or {"error": ...})."""
    st_path = td / "s.json"
    cmd = l2d + ["live", args.model, "--input", str(f), "--speed", "0", "--headless"]
    cmd += ["--quiet", "--block", str(args.block), "--stats", str(st_path)]
    recv: list[Receiver] = []
    if setup == "outputs":
        recv = [Receiver(), Receiver()]
        cmd += ["--osc", f"127.0.0.1:{recv[0].port}", "--vmc", f"127.0.0.1:{recv[1].port}"]
        cmd += ["--record", str(td / "out.bvh")]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    finally:
        for x in recv:
            x.close()
    if r.returncode != 0:
        return {"error": r.stderr[-500:]}
    st = json.loads(st_path.read_text())
    if recv:
        st["received"] = {
            "osc_datagrams": recv[0].datagrams,
            "osc_max_bytes": recv[0].max_bytes,
            "vmc_datagrams": recv[1].datagrams,
            "vmc_max_bytes": recv[1].max_bytes,
        }
    return st


def row_of(f: Path, setup: str, runs: list[dict]) -> dict:
    """The best run (lowest real-time factor) of a file and set-up, as a table row."""
    ok = [st for st in runs if "error" not in st]
    if not ok:
        return {"file": str(f), "setup": setup, "error": runs[-1]["error"]}
    st = min(ok, key=lambda s: s["realtime_factor"])
    row = {
        "file": f"{f.parent.name}/{f.name}",
        "setup": setup,
        "audio_s": round(st["audio_seconds"], 1),
        "rtf": st["realtime_factor"],
        "rtf_runs": [s["realtime_factor"] for s in ok],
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
    if "received" in st:
        row["received"] = st["received"]
        row["sinks"] = st.get("sinks", {})
    return row


def print_row(row: dict) -> None:
    if "error" in row:
        print(f"{row['file']} [{row['setup']}]: FAILED {row['error']}", file=sys.stderr)
        return
    print(
        f"{row['file'][:36]:36s} {row['setup']:7s} {row['audio_s']:6.1f} s  rtf "
        f"{row['rtf']:.4f} (cpu {row['cpu_rtf']:.4f})  block p50 {row['block_ms']['p50']:.3f} "
        f"p99 {row['block_ms']['p99']:.3f} max {row['block_ms']['max']:.2f} ms  bar p99 "
        f"{row['bar_decision_ms']['p99']:.2f} ms  load {row['load_1min']:.1f}  bars "
        f"{row['bars']}" + (f"  recv {row['received']}" if "received" in row else ""),
        flush=True,
    )


def summary(ok: list[dict], n_fig: int, failed: int) -> dict:
    """The figures of one set-up over its files."""
    audio = sum(r["audio_s"] for r in ok)
    out = {
        "model_figures": n_fig,
        "files": len(ok),
        "failed": failed,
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
        "load_1min_max": max(r["load_1min"] or 0.0 for r in ok),
    }
    rec = [r["received"] for r in ok if "received" in r]
    if rec:
        out["max_datagram_bytes"] = max(max(x["osc_max_bytes"], x["vmc_max_bytes"]) for x in rec)
    return out


def figures_of(setup: str, s: dict) -> list[dict]:
    """The headline figures of one set-up."""
    from tests.benchmarks.record import figure

    tag = "bare" if setup == "bare" else "with OSC + VMC + BVH recorder"
    figs = [
        figure(
            f"[{tag}] real-time factor (wall / audio), overall",
            s["rtf_overall"],
            readme=setup != "bare",
        ),
        figure(f"[{tag}] real-time factor, worst file", s["rtf_max"]),
        figure(f"[{tag}] block p99, worst file", s["block_p99_ms_max"], "ms"),
        figure(
            f"[{tag}] block p99, median over files",
            s["block_p99_ms_median"],
            "ms",
            readme=setup != "bare",
        ),
        figure(f"[{tag}] bar decision p99, worst file", s["bar_decision_p99_ms_max"], "ms"),
        figure(f"[{tag}] block thread-CPU p99, worst file", s["block_cpu_p99_ms_max"], "ms"),
        figure(f"[{tag}] 1-min load average at the end of a run, max", s["load_1min_max"]),
    ]
    if "max_datagram_bytes" in s:
        figs.append(figure(f"[{tag}] largest datagram received", s["max_datagram_bytes"], "bytes"))
    return figs


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("model")
    ap.add_argument(
        "--per-dance", type=int, default=None, help="ballroom songs per dance (default all)"
    )
    ap.add_argument("--block", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=3, help="runs per file and set-up (best kept)")
    ap.add_argument("--setups", default=",".join(SETUPS), help="bare,outputs (default both)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    setups = [x for x in args.setups.split(",") if x]
    if not setups or not set(setups) <= set(SETUPS):
        ap.error(f"--setups: a comma-separated subset of {','.join(SETUPS)}")
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}; skipping", file=sys.stderr)
        return 0
    l2d = [sys.executable, "-m", "learn2dance.realtime.cli.main"]
    n_fig = len(json.loads((Path(args.model) / "model.json").read_text())["labels"])
    print(f"model {args.model}: {n_fig} figures (bar units)", flush=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    rows = []
    with tempfile.TemporaryDirectory() as td:
        for f in files(args.per_dance):
            for setup in setups:
                runs = [run_once(l2d, args, f, setup, Path(td), env) for _ in range(args.repeats)]
                rows.append(row_of(f, setup, runs))
                print_row(rows[-1])
    summ: dict = {}
    figs: list[dict] = []
    for setup in setups:
        ok = [r for r in rows if r["setup"] == setup and "error" not in r]
        failed = sum(1 for r in rows if r["setup"] == setup and "error" in r)
        if ok:
            summ[setup] = summary(ok, n_fig, failed)
            figs += figures_of(setup, summ[setup])
    summ["load_average"] = os.getloadavg()
    print(json.dumps(summ, indent=1))
    if args.json and figs:
        from tests.benchmarks.record import figure, write

        first = summ[next(s for s in setups if s in summ)]
        head = [
            figure(
                f"files ({first['audio_s']} s of audio), failed, runs per file",
                f"{first['files']}, {first['failed']}, best of {args.repeats}",
            ),
            figure("model bar units", n_fig),
        ]
        details = {"summary": summ, "files": rows}
        write(args.json, "tests.benchmarks.bench_live", "Live engine speed", head + figs, details)
    return 0


if __name__ == "__main__":
    sys.exit(main())
