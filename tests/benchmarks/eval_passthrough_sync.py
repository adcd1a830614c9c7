"""Broadcast pass-through: are the passed-through sound and the poses in sync? Measured
through two PulseAudio null sinks: A (``l2d_null``, loaded by ``.ci/test``) and B
(``l2d_null2``, loaded here and unloaded after).

``paplay`` plays a click track (a click every beat, the bar's first louder) into A while
``l2d live MODEL --input pulse --pass-through --delay-bars L --osc 127.0.0.1:PORT``
records A's monitor and passes it through, delayed, to B (one full-duplex stream on the
ALSA ``pulse`` device, ``PULSE_SOURCE=l2d_null.monitor PULSE_SINK=l2d_null2``), and

- two recorder processes record A's and B's monitors; each sample is dated on the
  monotonic clock by PortAudio's ADC time of its callback: a click is *captured* at
  ``a`` (A) and *heard* at ``h`` (B);
- the engine's ``--stats`` give the monotonic time of its input's sample 0 from the
  duplex stream's ADC times (``source.pass_through.sample0_adc_monotonic``), so the click
  has the audio stamp ``s = a - sample0``;
- this process receives the OSC ``/l2d/pose`` frames and dates their arrival; the pose
  for ``s`` arrives at ``p`` = the arrival of frame ``k = round(s * fps)`` + ``s - k /
  fps``.

Per click the sync error is ``p - h`` (positive: the pose comes late). Target: within
one frame (1 / fps). Also reported: the sound's delay ``h - a`` and the poses' ``p - a``,
the figures of the clicks from 10 s after the first on (``from_10s``), and the output
process's pacing (``outputs``: frames paced, late, sent after their due time).

    python -m tests.benchmarks.eval_passthrough_sync MODEL_DIR [--delay-bars 1,2]
        [--seconds 30] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.benchmarks.eval_broadcast_sync import (
    PoseReceiver,
    click_track,
    error_figures,
    heard_times,
    live_command,
    sync_figures,
)
from tests.support.pulse import (
    SINK,
    SINK_B,
    load_null_sink,
    pulse_ready,
    start_recorder,
    unload_module,
)

#: seconds from starting ``l2d live`` to playing the clicks (model load, the duplex
#: stream's start-up stall on the ALSA pulse plugin)
SETTLE_S = 7.0


#: the clicks this long after the first are also summarised apart (``from_10s``): the
#: ALSA ``pulse`` plugin's DAC times settle over the stream's first ~20 s
STEADY_AFTER_S = 10.0

#: the sound-card input (the null sink's monitor) passed through to the output device
PASS_THROUGH_SOURCE = ["--input", "pulse", "--pass-through"]


def run_show(model: str, wav: Path, delay_bars: int, seconds: float, tmp: Path, rx, fps):  # noqa: ANN001, ANN201, PLR0913
    """Record A and B while ``l2d live --pass-through`` runs and the clicks play into A;
    returns (the engine's stats, recording A, recording B)."""
    sr_rec = 22050
    rec_s = SETTLE_S + seconds + 4.0 * delay_bars + 6.0
    rec = {k: tmp / f"rec_{k}" for k in "ab"}
    recs = [
        start_recorder(f"{SINK}.monitor", sr_rec, rec_s, rec["a"]),
        start_recorder(f"{SINK_B}.monitor", sr_rec, rec_s, rec["b"]),
    ]
    env = dict(os.environ, PULSE_SOURCE=f"{SINK}.monitor", PULSE_SINK=SINK_B)
    stats = tmp / "stats.json"
    cmd = live_command(model, PASS_THROUGH_SOURCE, delay_bars, rx.port, fps, stats)
    live = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(SETTLE_S)
        if live.poll() is not None:
            raise RuntimeError(f"l2d live ended early: {live.stderr.read()[-2000:]}")
        subprocess.run(["paplay", f"--device={SINK}", str(wav)], check=True, timeout=seconds + 30)
        time.sleep(4.0 * delay_bars + 2.0)
        live.send_signal(signal.SIGINT)
        _, err = live.communicate(timeout=60)
        if not stats.is_file():
            raise RuntimeError(f"l2d live wrote no stats (rc {live.returncode}): {err[-2000:]}")
        for r in recs:
            r.communicate(timeout=rec_s + 60)
    finally:
        for p in (live, *recs):
            if p.poll() is None:
                p.kill()
    out = [json.loads(stats.read_text())]
    for k in "ab":
        out.append(
            (np.load(str(rec[k]) + ".npy"), json.loads(Path(str(rec[k]) + ".json").read_text()))
        )
    return out


def pose_arrival(frames: list, s: np.ndarray, fps: float) -> np.ndarray:
    """Arrival of the pose stamped ``s`` (nan where its frame was not received)."""
    arrival = {int(idx): now for now, idx, _ in frames}
    k = np.round(s * fps).astype(int)
    got = np.array([arrival.get(int(i), np.nan) for i in k])
    return got + (s - k / fps)


def measure(model: str, delay_bars: int, seconds: float, fps: float = 60.0) -> dict:
    """One pass-through run at ``--delay-bars delay_bars``; the figures and details."""
    import soundfile as sf

    from learn2dance.realtime.choreography.model import DanceModel

    m = DanceModel.load(model)
    y, clicks = click_track(int(m.sample_rate), seconds, m.meter)
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "click.wav"
        sf.write(wav, y, int(m.sample_rate))
        rx = PoseReceiver()
        try:
            st, (rec_a, meta_a), (rec_b, meta_b) = run_show(
                model, wav, delay_bars, seconds, Path(tmp), rx, fps
            )
        finally:
            rx.close()
    a, dating_a = heard_times(rec_a, meta_a)
    h, dating_b = heard_times(rec_b, meta_b)
    n = min(a.size, h.size, clicks.size)  # the first onsets may be lost: align the last
    a, h = a[a.size - n :], h[h.size - n :]
    pt = st["source"]["pass_through"]
    s = a - pt["sample0_adc_monotonic"]
    p = pose_arrival(rx.frames, s, fps)
    ok = np.isfinite(p)
    err = p[ok] - h[ok]
    late = (a - a[0] >= STEADY_AFTER_S)[ok] if n else np.zeros(0, bool)
    return {
        **error_figures(err, fps),
        "from_10s": error_figures(err[late], fps),
        "delay_bars": delay_bars,
        "delay_s": st["broadcast"]["delay_s"],
        "clicks": int(clicks.size),
        "sound_delay_s_median": float(np.median(h - a)) if n else None,
        "sound_delay_spread_ms": float(np.ptp(np.percentile(h - a, [10, 90])) * 1e3) if n else None,
        "pose_delay_s_median": float(np.median(p[ok] - a[ok])) if ok.any() else None,
        "sync_errors_ms": [round(float(e) * 1e3, 2) for e in err],
        "recorder_a": dating_a,
        "recorder_b": dating_b,
        "source": st["source"],
        "broadcast": st["broadcast"],
        "interrupted": st.get("interrupted"),
        "outputs": st.get("sinks", {}).get("outputs"),
        "pose_frames_received": len(rx.frames),
    }


def main(argv: list[str] | None = None) -> int:
    from tests.benchmarks import record

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("--delay-bars", default="1,2", help="comma-separated, each >= 1")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    why = pulse_ready()
    if why:
        print(f"eval_passthrough_sync: {why}", file=sys.stderr)
        return 1
    runs, figs = {}, []
    module = load_null_sink(SINK_B)
    try:
        for L in (int(x) for x in a.delay_bars.split(",")):
            r = runs[f"delay_{L}"] = measure(a.model, L, a.seconds)
            print(json.dumps(r, indent=1))
            sound = record.figure(
                f"delay {L} bars: sound delay (B - A), median", r["sound_delay_s_median"], "s"
            )
            figs += sync_figures(L, r, [sound])
            e10 = r["from_10s"]["sync_error_ms"]
            figs += [
                record.figure(f"delay {L} bars: from 10 s on: {what}", e10[k], "ms")
                for what, k in (
                    ("90th percentile of abs(sync error)", "p90_abs"),
                    ("max abs(sync error)", "max_abs"),
                )
            ]
    finally:
        unload_module(module)
    if a.json:
        record.write(
            a.json,
            "tests.benchmarks.eval_passthrough_sync",
            "Broadcast pass-through: sound and poses through two null sinks",
            figs,
            runs,
            argv=argv,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
