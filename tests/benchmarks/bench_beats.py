"""Cost per block and real-time factor of the causal beat tracker alone.

Feeds a synthetic 4/4 track (drums, bass, chords; 60 s by default) block by block, times
every ``process`` call with ``perf_counter_ns`` and prints the real-time factor (tracker
time / audio time), the median, p99 and max cost per block, and the same for other block
sizes. Wall-clock per-block costs include any time the OS gives other processes (on a
shared machine p99/max grow with the load average, printed in the header); the thread
CPU time is the tracker's own cost. The run at ``--block`` is repeated ``--runs`` times
(a fresh tracker each) and the fastest is reported, with every run's RTF in the record:
on a shared 2-CPU machine single runs of the same code differ by up to 1.5x. Single
thread (OMP/BLAS set to 1 thread).

Usage::

    python -m tests.benchmarks.bench_beats [--sr 44100] [--block 512] [--seconds 60] [--runs 3] [--json OUT]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from learn2dance.realtime.beats.synthetic import synth_track  # noqa: E402
from learn2dance.realtime.beats.tracker import BeatTracker  # noqa: E402


def make_tracker(kind: str, sr: int, activation: str):
    """``new``: the network + bar-pointer tracker; ``old``: ``BeatTracker``; ``hybrid``:
    ``BeatTracker`` with the network's downbeat evidence (``beats.factory``'s settings)."""
    if kind == "hybrid":
        from learn2dance.realtime.beats.factory import HYBRID, make_live_tracker

        return make_live_tracker(sr, HYBRID)
    if kind == "new":
        from learn2dance.realtime.beats.neural import NeuralBeatTracker

        return NeuralBeatTracker(sr)
    return BeatTracker(sr, activation=activation)


def bench(
    y: np.ndarray,
    sr: int,
    block: int,
    repeats: int = 1,
    activation: str = "learned",
    tracker: str = "hybrid",
) -> dict:
    bt = make_tracker(tracker, sr, activation)
    costs = []
    cpu_costs = []
    total = 0.0
    cpu0 = time.thread_time()
    for _ in range(repeats):
        bt.reset()
        for i in range(0, y.shape[0] - block + 1, block):
            b = y[i : i + block]
            c0 = time.thread_time_ns()
            t0 = time.perf_counter_ns()
            bt.process(b)
            dt = time.perf_counter_ns() - t0
            cpu_costs.append(time.thread_time_ns() - c0)
            costs.append(dt)
            total += dt
    cpu = time.thread_time() - cpu0
    c = np.asarray(costs) * 1e-3  # microseconds
    cc = np.asarray(cpu_costs) * 1e-3
    audio_s = repeats * (y.shape[0] // block) * block / sr
    block_us = 1e6 * block / sr
    return {
        "sr": sr,
        "block": block,
        "audio_s": audio_s,
        "rtf": total * 1e-9 / audio_s,
        "rtf_cpu": cpu / audio_s,
        "block_cost_us": {
            "median": float(np.median(c)),
            "p99": float(np.percentile(c, 99)),
            "max": float(c.max()),
        },
        "block_cpu_us": {
            "median": float(np.median(cc)),
            "p99": float(np.percentile(cc, 99)),
            "max": float(cc.max()),
        },
        "block_duration_us": block_us,
        "p99_fraction_of_block": float(np.percentile(c, 99) / block_us),
        "latency_s_declared": bt.latency_s,
    }


def _print_table(rows: list[dict], args: argparse.Namespace) -> None:
    print(
        f"# bench_beats: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"{os.cpu_count()} cpus, load avg {os.getloadavg()[0]:.2f}, tracker {args.tracker}"
    )
    print(
        "| sr | block | audio s | RTF wall | RTF thread CPU | median us/block | p99 us/block "
        "| max us/block | CPU p99 us/block | CPU max us/block | block duration us |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        c = r["block_cost_us"]
        print(
            f"| {r['sr']} | {r['block']} | {r['audio_s']:.1f} | {r['rtf']:.4f} | {r['rtf_cpu']:.4f} | "
            f"{c['median']:.0f} | "
            f"{c['p99']:.0f} | {c['max']:.0f} | {r['block_cpu_us']['p99']:.0f} | "
            f"{r['block_cpu_us']['max']:.0f} | {r['block_duration_us']:.0f} |"
        )
    print(f"declared latency {1e3 * rows[0]['latency_s_declared']:.1f} ms (+ up to one block)")
    walls = ", ".join(f"{v:.4f}" for v in rows[0]["runs_rtf_wall"])
    print(f"block {args.block}: RTF wall of the {args.runs} runs {walls} (the table: the fastest)")


def _write_record(rows: list[dict], args: argparse.Namespace, argv: list[str] | None) -> None:
    from tests.benchmarks.record import figure, write

    r = rows[0]
    what = {"new": "network tracker", "hybrid": "hybrid tracker"}.get(
        args.tracker, f"classic tracker, activation {args.activation}"
    )
    tag = f"{r['sr']} Hz, {r['block']}-sample blocks, {what}"
    n = len(r["runs_rtf_wall"])
    figs = [
        figure(
            f"real-time factor, wall clock ({tag}), best of {n} runs",
            r["rtf"],
            readme=args.tracker == "hybrid" and args.activation == "learned",
        ),
        figure(f"real-time factor, thread CPU ({tag}), that run", r["rtf_cpu"]),
        figure(
            f"real-time factor, wall clock, median of the {n} runs",
            float(np.median(r["runs_rtf_wall"])),
        ),
        figure("median cost per block", r["block_cost_us"]["median"] / 1e3, "ms", digits=3),
        figure("p99 cost per block", r["block_cost_us"]["p99"] / 1e3, "ms", digits=3),
        figure("block duration", r["block_duration_us"] / 1e3, "ms", digits=3),
        figure("declared latency (+ up to one block)", 1e3 * r["latency_s_declared"], "ms"),
    ]
    write(args.json, "tests.benchmarks.bench_beats", "Beat tracker cost", figs, rows, argv)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sr", type=int, default=44100, help="sample rate, Hz (default 44100)")
    ap.add_argument("--block", type=int, default=512, help="block size, samples (default 512)")
    ap.add_argument("--seconds", type=float, default=60.0, help="audio length, s (default 60)")
    ap.add_argument(
        "--activation", default="learned", help="learned (default), flux or a weights .npz"
    )
    ap.add_argument(
        "--tracker",
        choices=["new", "old", "hybrid"],
        default="hybrid",
        help="hybrid (default, what l2d live and l2d beats --online run): BeatTracker with "
        "the network's downbeat evidence; old: the classic BeatTracker; new: the network "
        "tracker (NeuralBeatTracker)",
    )
    ap.add_argument(
        "--runs",
        type=int,
        default=3,
        help="runs at --block, a fresh tracker each; the record keeps the fastest (the "
        "least disturbed by other processes) and lists every run's RTF (default 3)",
    )
    ap.add_argument("--json", default=None, help="write results here")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    bars = int(args.seconds * 120 / 60 / 4) + 1
    tr = synth_track(args.sr, meter=4, bpm=120, bars=bars, seed=1)
    y = tr.y[: int(args.seconds * args.sr)]
    kw = {"activation": args.activation, "tracker": args.tracker}
    runs = [bench(y, args.sr, args.block, **kw) for _ in range(args.runs)]
    best = min(runs, key=lambda r: r["rtf"])
    best["runs_rtf_wall"] = [r["rtf"] for r in runs]
    best["runs_rtf_cpu"] = [r["rtf_cpu"] for r in runs]
    rows = [best]
    for blk in (64, 4096):
        if blk != args.block:
            rows.append(bench(y, args.sr, blk, **kw))
    _print_table(rows, args)
    if args.json:
        _write_record(rows, args, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
